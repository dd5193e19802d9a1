# Local CSV metrics (default): <run dir>/csv/version_0/metrics.csv
csv:
  name: csv
  save_dir: ${paths.output_dir}
