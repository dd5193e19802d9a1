csv:
  name: csv
  save_dir: ${paths.output_dir}
tensorboard:
  name: tensorboard
  save_dir: ${paths.output_dir}
