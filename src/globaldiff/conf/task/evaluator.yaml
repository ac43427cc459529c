# Train the FGD evaluator: a motion autoencoder over local 6D rotations that gives one feature row
# per 16 frames. It is trained on every training speaker whatever data.speakers says, on 64-frame
# windows, and never shared with L_m's VAE. It stops at a validation-reconstruction plateau.
name: evaluator
monitor: val/loss
data_overrides:
  speakers: all
  window: 64
  stride: 16
  # Mirrored windows, as every evaluator so far was trained (the generator's data no longer
  # mirrors by default): keeps the ruler, and its cached checkpoint, unchanged.
  mirror_prob: 0.5
# The plateau: stop when val/loss (about the unexplained share of the variance) has not improved by
# min_delta for patience validations (pretrain.evaluator validates every 100 steps). Measured on
# the synthetic corpus: about 0.24 after 1100 steps, 0.22-0.24 from there on (docs/metrics.md).
early_stopping:
  patience: 3
  min_delta: 0.005
module:
  _target_: globaldiff.lightning.evaluator_module.EvaluatorModule
  optimizer:
    _target_: torch.optim.AdamW
    _partial_: true
    lr: 1.0e-3
    weight_decay: 0.0
  # global: per-channel mean removed, one scale for all channels, so no channel is weighted by
  # its own (possibly tiny) variance; raw did not train, channel favours near-constant channels
  # (docs/metrics.md: the measurement behind it).
  input_norm: global
  std_floor: 1.0e-2
