# Train the GlobalDiff generator (flow matching + constraints) and its face branch.
name: generator
monitor: val/loss
# After training: evaluate these splits with the best checkpoint (needs the evaluator) and write
# results.json and results.md in the run directory; and render a ground truth | generated clip.
evaluate_splits: []
# The checkpoint those splits are scored with: best (on the monitored metric) or last (the model
# after every training step).
evaluate_checkpoint: best
render_clip: false
# Method settings follow the official code (docs/official-recipe.md lists each difference and
# its switch); the optimiser schedule here is the quickstart's, the paper's is in experiment=paper_*.
module:
  _target_: globaldiff.lightning.GlobalDiffModule
  optimizer:                      # globaldiff.lightning.optim: any torch optimizer, as a partial
    _target_: torch.optim.AdamW
    _partial_: true
    lr: 2.0e-4
    weight_decay: 0.0
    fused: true                   # one kernel for all parameters: the same update, 4x faster on CPU
                                  # (dropped under mixed precision with clipping: optim._fusable)
  scheduler:                      # 100 warm-up steps, then constant; null: constant
    _target_: globaldiff.lightning.optim.linear_warmup
    _partial_: true
    warmup_steps: 100
  cond_drop_prob: 0.1
  cond_drop: batch                # one draw for the whole batch (official); sample: per sample
  guidance_scale: 0.0
  ema_decay: 0.999
  face_weight: 1.0
  motion_normalization: none      # raw 6D + metres (official); channel: per-channel standardised
  audio_normalization: channel     # standardised audio features; none: raw (official)
  smoothing_window: 7             # Savitzky-Golay on every generated window (0: off)
  smoothing_polyorder: 2
  join: average                   # windows meet 50/50 (official); crossfade: linear fade
  flow:
    _target_: globaldiff.flow.FlowMatching
    sigma_min: 1.0e-3
    steps: 5
    solver: reinterpolate         # the official sampler; midpoint, euler: ODE steps
    seed_blend: 0.5               # predictions' seed frames averaged with the seed (0: off)
