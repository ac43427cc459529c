# The paper's size: 6 blocks per stream, width 384, 8 heads.
defaults:
  - face: paper
  - _self_
generator:
  _target_: globaldiff.models.generator.TwoStreamFlowNet
  num_speakers: 31
  expression_dim: 100   # the face branch's (detached) expressions into both streams; 0: none
  droppable: [speaker]  # what guidance drops (official); [audio, speaker, seed]: everything
  width: 384
  depth: 6
  heads: 8
  dropout: 0.0
vae:
  _target_: globaldiff.models.vae.MultiScaleMotionVAE
  width: 256
  latent_dim: 128
  depth: 2
  heads: 4
# One feature row per 16 frames; 64 features for BEAT2, whose splits give thousands of rows.
evaluator:
  _target_: globaldiff.models.evaluator.MotionAutoencoder
  width: 256
  feature_dim: 64
