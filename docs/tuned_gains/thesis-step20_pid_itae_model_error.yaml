# delta tune thesis-step20 --controller pid --cost itae --budget 45 --set payload_kg=0.5 --set model_error=0.2
controller: pid
gains:
  kp: 106.591
  ki: 11.6909
  kd: 6.78209
  n: 1000.0
tuned:
  scenario: thesis-step20
  cost: itae
  value: 0.0018219560268785664
  start_value: 0.03459919520945819
  evaluations: 45
  settings:
    payload_kg: 0.5
    model_error: 0.2
