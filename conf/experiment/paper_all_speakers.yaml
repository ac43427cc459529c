# @package _global_
# The paper's main setting: BEAT2, all 25 speakers, paper-size model, 4 GPUs (DDP, NCCL).
#   globaldiff-train experiment=paper_all_speakers paths.data_dir=/data/BEAT2
# data.batch_size is per GPU: 32 x 4 GPUs = a global batch of 128.
defaults:
  - override /task: generator
  - override /data: beat2_all
  - override /model: paper
  - override /trainer: ddp
  - override /callbacks: evaluation

data:
  batch_size: 32
  num_workers: 8
trainer:
  max_epochs: 400
  log_every_n_steps: 50
callbacks:
  evaluation:
    every_n_epochs: 10
task:
  evaluate_splits: [test]
  render_clip: true
pretrain:
  vae:
    max_epochs: 100
  evaluator:  # to a validation plateau (task.early_stopping), step-based like the quickstart's
    max_steps: 30000
    val_check_interval: 1000
