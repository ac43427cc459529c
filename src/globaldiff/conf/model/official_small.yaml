# The authors' network (model=official: DiffusionDITNetPartsFixedExpressions2PostNorm, ported in
# globaldiff.models.official) at model=small's size: width 128, 2 post-norm blocks per stream,
# 4 heads, with small's face branch, VAE and evaluator. The network row of the synthetic ablation
# (docs/results/ablation_synthetic.md): the same budget as model=small, the authors' blocks.
defaults:
  - small
  - _self_
generator:
  _target_: globaldiff.models.official.OfficialPartsNet
