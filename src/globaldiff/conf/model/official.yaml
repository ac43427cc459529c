# The authors' network (DiffusionDITNetPartsFixedExpressions2PostNorm of their Scripts/FM/Net.py,
# ported in globaldiff.models.official: docs/official-recipe.md, row 13) at their size, width 384,
# 6 post-norm blocks per stream, 8 heads, 43.1M parameters; the face branch, VAE and evaluator of
# model=paper.
defaults:
  - paper
  - _self_
generator:
  _target_: globaldiff.models.official.OfficialPartsNet
