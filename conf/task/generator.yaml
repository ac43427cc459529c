# Train the GlobalDiff generator (flow matching + constraints) and its face branch.
name: generator
monitor: val/loss
# After training: evaluate these splits with the best checkpoint (needs the evaluator) and write
# results.json and results.md in the run directory; and render a ground truth | generated clip.
evaluate_splits: []
render_clip: false
module:
  _target_: globaldiff.lightning.GlobalDiffModule
  lr: 2.0e-4
  weight_decay: 0.0
  warmup_steps: 100
  cond_drop_prob: 0.1
  guidance_scale: 0.0
  ema_decay: 0.999
  face_weight: 1.0
  flow:
    _target_: globaldiff.flow.FlowMatching
    sigma_min: 1.0e-3
    steps: 5
    solver: midpoint
