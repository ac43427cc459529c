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
# progress when one of these signals arrives (null: not on a signal): USR2 (what submitit and
# hydra/launcher=slurm send before a timeout or a preemption) is then handed on, so submitit
# requeues the job; TERM (kill, schedulers) and INT (Ctrl+C) stop the run with status 143 / 130.
last_checkpoint:
  _target_: globaldiff.lightning.checkpointing.LastCheckpoint
  dirpath: ${run_dir}/checkpoints
  every_n_steps: 100
  save_on_signal: [USR2, TERM, INT]
# Progress: Lightning's rich bar on a terminal; when the output is a file or a pipe (> log 2>&1,
# SLURM), a log line (step/max, epoch, loss, elapsed, steps/s, ETA) every every_n_steps optimizer
# steps or every_n_seconds, whichever comes first, and one after each validation.
# style: auto (by whether stdout is a terminal) | bar | lines; null leaves Lightning's default bar.
progress:
  _target_: globaldiff.lightning.progress.console_progress
  style: auto
  every_n_steps: 50
  every_n_seconds: 30
# The first non-finite loss term stops training at its step (status 3, a 'diverged' record), and
# no checkpoint is written with non-finite weights (docs/faults.md). every_n_steps: how often the
# flags are read on the host (null: every step on a CPU, every log_every_n_steps on a GPU).
nonfinite:
  _target_: globaldiff.lightning.nonfinite.NonFiniteGuard
  every_n_steps: null
