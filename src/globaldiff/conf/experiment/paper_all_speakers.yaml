# @package _global_
# The paper's main setting: BEAT2, all 25 speakers, paper-size model, 4 GPUs (DDP, NCCL).
#   globaldiff-train experiment=paper_all_speakers paths.data_dir=/data/BEAT2
# data.batch_size is per GPU, as in the official code: 128 x 4 GPUs = a global batch of 512.
# The official schedule (Scripts/FM/TrainFixedExpressions.py): Adam at a constant 1e-4,
# clip_grad_value_(1.0), fp32, 1000 epochs, no EMA; VAEs 200 epochs (Scripts/VAE/Train_MaskedVAE.py);
# WavLM-large features (audio=wavlm reads a local model folder, GLOBALDIFF_WAVLM_DIR).
# Time, an ESTIMATE from FLOPs (not measured; docs/results/paper_gpu_estimate.md):
#   11-39 s an epoch, 3.1-10.9 h for 1000 epochs on 4 H100 SXM at fp32.
defaults:
  - override /task: generator
  - override /data: beat2_all
  - override /model: paper
  - override /trainer: ddp
  - override /callbacks: evaluation
  - override /audio: wavlm

data:
  batch_size: 128
  num_workers: 8
trainer:
  max_epochs: 1000
  precision: 32
  gradient_clip_val: 1.0
  gradient_clip_algorithm: value
  log_every_n_steps: 50
callbacks:
  evaluation:
    every_n_epochs: 10
task:
  evaluate_splits: [test]
  module:
    optimizer:                    # Adam 1e-4, constant (the official schedule)
      _target_: torch.optim.Adam
      lr: 1.0e-4
    scheduler: null
    ema_decay: 0.0
  render_clip: true
pretrain:
  vae:
    max_epochs: 200
  evaluator:  # to a validation plateau (task.early_stopping), step-based like the quickstart's
    max_steps: 30000
    val_check_interval: 1000
