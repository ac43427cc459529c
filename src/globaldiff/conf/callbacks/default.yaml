checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${run_dir}/checkpoints
  filename: "best-step{step:06d}"
  monitor: ${task.monitor}
  mode: min
  save_top_k: 1
  save_last: true
  auto_insert_metric_name: false
# last.ckpt is the newest state: also every N steps between validations and when fit ends (by
# max_steps, max_epochs or an early stop), written atomically; and at the end of the step in
# progress when the preemption signal arrives (USR2: what submitit and hydra/launcher=slurm send
# before a timeout or a preemption), before submitit requeues the job (null: not on a signal).
last_checkpoint:
  _target_: globaldiff.lightning.checkpointing.LastCheckpoint
  dirpath: ${run_dir}/checkpoints
  every_n_steps: 100
  save_on_signal: USR2
# Progress: Lightning's rich bar on a terminal; when the output is a file or a pipe (> log 2>&1,
# SLURM), a log line (step/max, epoch, loss, elapsed, steps/s, ETA) every every_n_steps optimizer
# steps or every_n_seconds, whichever comes first, and one after each validation.
# style: auto (by whether stdout is a terminal) | bar | lines; null leaves Lightning's default bar.
progress:
  _target_: globaldiff.lightning.progress.console_progress
  style: auto
  every_n_steps: 50
  every_n_seconds: 30
