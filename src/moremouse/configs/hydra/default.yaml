# Hydra run/sweep folders. Outputs of one run (checkpoints, metrics, images) stay inside its run dir.
# The folder name ends in the process id, so runs started in the same second get different folders.
run:
  dir: outputs/${task_name}/${now:%Y-%m-%d_%H-%M-%S}_${moremouse.run_tag:}
sweep:
  dir: multirun/${task_name}/${now:%Y-%m-%d_%H-%M-%S}_${moremouse.run_tag:}
  subdir: ${hydra.job.num}
# .hydra/ (config, hydra config, overrides) is written by the commands themselves, after their checks,
# and never into a folder that already has one: a refused moremouse-train leaves an old run untouched.
output_subdir: null
job:
  chdir: false
# The job log (<run dir>/<job>.log) is opened at its first line, not at start-up, and a refused
# output folder is reported on stderr only: a command refused before any work leaves the job log
# of a folder that belongs to another run untouched.
job_logging:
  handlers:
    file:
      delay: true
