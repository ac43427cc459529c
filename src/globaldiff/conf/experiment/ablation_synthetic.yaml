# @package _global_
# The synthetic ablation's schedule under the official defaults: 4000 steps, the first length at
# which one seed separates local from full (docs/results/ablation_length.md; below 3000 steps the
# raw-frame models do not move). Each job is the quickstart pipeline without the clip: it trains,
# then evaluates val and test into its results.json. The sweep has a fixed folder, so that a rerun
# with ckpt_path=last resumes its killed job and skips its finished ones (docs/resume.md):
#   globaldiff-train -m experiment=ablation_synthetic '+ablation=glob(*)' seed=0,1,2 ckpt_path=last
#   globaldiff-report outputs/multirun/ablation_synthetic
# About 31-47 min a job at 1 thread, two jobs side by side on 2 CPU cores (AMD EPYC; 5.9 h for
# all 18 jobs, measured: docs/results/ablation_synthetic.md, which holds the table);
# benchmarks/ablation_complete.py runs the five rows and the authors' network as two such lanes,
# then scores them.
defaults:
  - override /task: quickstart
  - override /data: synthetic
  - override /model: small
  - override /trainer: cpu

task:
  render_clip: false
  # Score the model after all 4000 steps, as docs/results/ablation_length.md measured it: the
  # best checkpoint on val/loss is an early one (step 490 for local seed 0, measured), which
  # would make every row a ~500-step model whatever the schedule, and one such checkpoint had a
  # reversed head (docs/results/ablation_synthetic_first_sweep.md).
  evaluate_checkpoint: last
  # The official raw frames, as the published table was measured (the quickstart's budget
  # setting, channel-normalised frames, is not an ablation row).
  module:
    motion_normalization: none
trainer:
  max_steps: 4000
  max_epochs: -1

hydra:
  sweep:
    dir: ${paths.output_dir}/multirun/ablation_synthetic
