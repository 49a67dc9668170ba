# delta tune thesis-circle --controller pid --cost rms --budget 45 --set payload_kg=0.5 --set model_error=0.2
controller: pid
gains:
  kp: 137.919
  ki: 724.197
  kd: 2.82183
  n: 2000.0
tuned:
  scenario: thesis-circle
  cost: rms
  value: 0.00044063439739944644
  start_value: 0.0040097739782085804
  evaluations: 45
  settings:
    payload_kg: 0.5
    model_error: 0.2
