# delta tune thesis-step10 --controller pid --cost itae --budget 45
controller: pid
gains:
  kp: 89.5675
  ki: 83.5056
  kd: 2.65568
  n: 2000.0
tuned:
  scenario: thesis-step10
  cost: itae
  value: 0.0006111905835757147
  start_value: 0.0030849451873802523
  evaluations: 45
  settings: {}
