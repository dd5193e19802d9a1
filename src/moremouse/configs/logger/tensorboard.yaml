csv:
  name: csv
tensorboard:
  name: tensorboard
