# delta tune thesis-step10 --controller pid --cost itae --budget 45 --set payload_kg=0.5 --set model_error=0.2
controller: pid
gains:
  kp: 45.356
  ki: 119.998
  kd: 1.82091
  n: 2000.0
tuned:
  scenario: thesis-step10
  cost: itae
  value: 0.0015990169758582935
  start_value: 0.007247076286598526
  evaluations: 45
  settings:
    payload_kg: 0.5
    model_error: 0.2
