# delta tune thesis-step20 --controller pid --cost itae --budget 45
controller: pid
gains:
  kp: 128.093
  ki: 41.6039
  kd: 4.24053
  n: 1000.0
tuned:
  scenario: thesis-step20
  cost: itae
  value: 0.0022545420023631206
  start_value: 0.026416659442611918
  evaluations: 45
  settings: {}
