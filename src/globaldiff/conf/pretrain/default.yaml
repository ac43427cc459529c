# How the shared "auto" VAE and FGD evaluator are trained (trainer settings) and where they live;
# read by globaldiff-train and, for evaluator_ckpt_path=auto, by globaldiff-eval.
dir: ${paths.cache_dir}/pretrained
seed: 0
vae:
  max_epochs: 12
  max_steps: -1
evaluator:
  # Step-based, to a validation-reconstruction plateau: validate every 100 steps and stop when
  # val/loss has not improved for task.early_stopping.patience validations (max 3000 steps).
  max_epochs: -1
  max_steps: 3000
  val_check_interval: 100
  check_val_every_n_epoch: null
# What every pretraining job sets over the config that asked for it: one device (inside a DDP or
# SLURM job too: one process builds it under a lock while the others wait), no debug modes, no
# test split, nothing resumed, and no pretrained artefacts of its own. pretrain.<stage> (above)
# then sets its length.
job:
  trainer:
    devices: 1
    num_nodes: 1
    strategy: auto
    fast_dev_run: false
    overfit_batches: 0.0
    val_check_interval: null
    max_steps: -1
  test: false
  print_config: false
  ckpt_path: null
  vae_ckpt_path: null
  evaluator_ckpt_path: null
