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
# max_steps, max_epochs or an early stop), written atomically.
last_checkpoint:
  _target_: globaldiff.lightning.checkpointing.LastCheckpoint
  dirpath: ${run_dir}/checkpoints
  every_n_steps: 100
