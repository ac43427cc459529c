# TensorBoard event files in <run_dir>/tensorboard/ (tensorboard --logdir outputs/).
tensorboard:
  _target_: lightning.pytorch.loggers.TensorBoardLogger
  save_dir: ${run_dir}
  name: tensorboard
  version: ""
  default_hp_metric: false
