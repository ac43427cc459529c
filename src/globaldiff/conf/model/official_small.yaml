# The authors' network (model=official) at the quickstart's width: 2 blocks per stream, width 128,
# 4 heads; the face branch, VAE and evaluator of model=small (so the shipped rulers and VAE apply).
defaults:
  - small
  - _self_
generator:
  _target_: globaldiff.models.official.OfficialPartsNet
