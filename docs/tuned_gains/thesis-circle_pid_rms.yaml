# delta tune thesis-circle --controller pid --cost rms --budget 45
controller: pid
gains:
  kp: 122.42
  ki: 881.389
  kd: 1.30316
  n: 2000.0
tuned:
  scenario: thesis-circle
  cost: rms
  value: 0.00024005378377898876
  start_value: 0.00247350914065822
  evaluations: 45
  settings: {}
