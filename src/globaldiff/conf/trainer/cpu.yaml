_target_: lightning.pytorch.Trainer
accelerator: cpu
devices: 1
strategy: auto
num_nodes: 1
precision: 32-true
# The quickstart's budget: 750 steps (75 epochs of the default corpus's 10 steps) keep the main job
# within 10 minutes on a 2-core AMD EPYC (README.md measures it).
max_epochs: 75
max_steps: -1
val_check_interval: null
# Validate every 5 epochs: the small corpus's 10-step epochs made a validation after each cost
# 14% of the quickstart's training (docs/benchmarks.md); every 5 it is under 5%.
check_val_every_n_epoch: 5
log_every_n_steps: 10
gradient_clip_val: 1.0
deterministic: false
enable_progress_bar: true
# Checkpoints are written to a temporary file and renamed: never half-written, even on kill -9.
# The previous step's last.ckpt is kept as last-prev.ckpt, the fallback of ckpt_path=last when
# last.ckpt is damaged (one checkpoint more on disk; [] keeps none). docs/faults.md.
plugins:
  - _target_: globaldiff.utils.checkpoint.AtomicCheckpointIO
    keep_previous: [last.ckpt]
