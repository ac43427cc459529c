# @package _global_
# The single-speaker setting of the BEAT2 literature (speaker 2, "scott"), on one GPU.
#   globaldiff-train experiment=paper_speaker2 paths.data_dir=/data/BEAT2
defaults:
  - override /task: generator
  - override /data: beat2_speaker2
  - override /model: paper
  - override /trainer: gpu
  - override /callbacks: evaluation

data:
  batch_size: 64
  num_workers: 8
trainer:
  max_epochs: 400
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
    max_steps: 10000
    val_check_interval: 500
