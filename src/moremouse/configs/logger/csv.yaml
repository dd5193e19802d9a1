# Local CSV metrics (default): <run dir>/csv/version_0/metrics.csv. Every logger writes into the run
# folder (the checkpoint's run folder when resuming with ckpt_path=); save_dir overrides it.
csv:
  name: csv
