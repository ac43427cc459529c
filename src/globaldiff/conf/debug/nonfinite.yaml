# @package _global_
# Does a divergence stop this setup cleanly (one line, status 3, a 'diverged' record, no NaN
# checkpoint)? NaN in the batch of step 5 on every rank (rank: 1 for one DDP rank alone), or
# where=weights: NaN in a weight after step 5, which the next checkpoint save must refuse.
#   globaldiff-train debug=nonfinite [callbacks.inject_nonfinite.step=20] [trainer=ddp_sim ...]
callbacks:
  inject_nonfinite:
    _target_: globaldiff.lightning.nonfinite.InjectNonFinite
    step: 5
    rank: null
    where: loss
