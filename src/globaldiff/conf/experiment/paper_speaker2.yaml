# @package _global_
# The single-speaker setting of the BEAT2 literature (speaker 2, "scott"), on one GPU.
#   globaldiff-train experiment=paper_speaker2 paths.data_dir=/data/BEAT2
# The official schedule (Scripts/FM/TrainFixedExpressions.py): Adam at a constant 1e-4,
# clip_grad_value_(1.0), fp32, 1000 epochs, no EMA; VAEs 200 epochs (Scripts/VAE/Train_MaskedVAE.py);
# WavLM-large features (audio=wavlm reads a local model folder, GLOBALDIFF_WAVLM_DIR).
# Time, an ESTIMATE from FLOPs (not measured; docs/results/paper_gpu_estimate.md):
#   3-8 s an epoch, 52 min-2.3 h for 1000 epochs on one H100 SXM at fp32.
defaults:
  - override /task: generator
  - override /data: beat2_speaker2
  - override /model: paper
  - override /trainer: gpu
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
    max_steps: 10000
    val_check_interval: 500
