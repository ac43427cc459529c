# Trains in minutes on 2 CPU cores.
defaults:
  - face: small
  - _self_
generator:
  _target_: globaldiff.models.generator.TwoStreamFlowNet
  num_speakers: 31
  expression_dim: 100   # the face branch's (detached) expressions into both streams; 0: none
  droppable: [speaker]  # what guidance drops (official); [audio, speaker, seed]: everything
  width: 128
  depth: 2
  heads: 4
  dropout: 0.0
vae:
  _target_: globaldiff.models.vae.MultiScaleMotionVAE
  width: 128
  latent_dim: 64
  depth: 1
  heads: 4
# One feature row per 16 frames; 16 features, so that a split's ~440 rows estimate the 16 x 16
# covariance (docs/metrics.md: the measurement behind width and features).
evaluator:
  _target_: globaldiff.models.evaluator.MotionAutoencoder
  width: 128
  feature_dim: 16
