# globaldiff-eval: score motion on whole recordings of a split, with the metrics group's protocol.
#   globaldiff-eval ckpt_path=<generator ckpt> split=val|test        generate and score a generator
#   globaldiff-eval pred_dir=<folder of BEAT2 npz> split=test         score any method's motion files
#       [data=beat2_speaker2 data.root=<corpus>] [evaluator_ckpt_path=PATH|auto|null]
defaults:
  - _self_
  - paths: default
  - data: synthetic
  - audio: librosa
  # The evaluator's architecture and pretraining, for evaluator_ckpt_path=auto (the same keys as
  # globaldiff-train, so both find the same cached evaluator).
  - model: small
  - pretrain: default
  - metrics: default
  - trainer: cpu
  # the run and sweep folders of every app (conf/hydra/output/globaldiff.yaml)
  - override hydra/output: globaldiff

# What to score: a generator checkpoint, or a folder of motion files (one of the two).
ckpt_path: null
pred_dir: null
# The FGD evaluator: a checkpoint, auto (the cached evaluator of this corpus, built if missing;
# the default in both modes), or null (FGD is null, every other metric is still computed).
evaluator_ckpt_path: auto
split: val
seed: 0
# Generator mode: solver steps (null: the checkpoint's own) and precision. Evaluation samples in
# float32 whatever the hardware, so metrics do not depend on it (recorded in metrics.json).
steps: null
precision: "32"
# Other generation settings than the checkpoint's (null: its own), e.g. sampling.smoothing_window=0
# for no filter (docs/official-recipe.md); recorded in metrics.json.
sampling:
  smoothing_window: null     # 0: no window filter (7: the official one)
  smoothing_polyorder: null
  join: null                 # average (official) or crossfade
  solver: null               # reinterpolate (official), midpoint or euler
  seed_blend: null           # 0.5 (official), 0: off
  use_ema: null              # false: the trained weights instead of their moving average
# Files mode: a prediction must cover at least this share of its recording's frames.
min_coverage: 0.9
max_sequences: null
run_dir: ${hydra:runtime.output_dir}
run_group: eval/${split}
print_config: false
# A checkpoint of the official training script (ckpt_path=<its epoch_N>) reads the expressions of
# the authors' face model: found beside it (../SimpleSpeechModel/best.zip), in repo (a clone of
# github Xiangyue-Zhang/GlobalDiff), or at face (docs/official-release.md). heads: its network's
# (the weights do not record them; null: the official 8).
official:
  repo: null
  face: null
  heads: null
