# @package _global_
# Hyper-parameter search with Optuna (pip install 'globaldiff[sweep]'):
#   globaldiff-train -m hparams_search=optuna task=generator
# Minimises the validation FGD the job returns (train() returns it as the objective).
defaults:
  - override /hydra/sweeper: optuna

optimized_metric: val/fgd

hydra:
  mode: MULTIRUN
  sweeper:
    _target_: hydra_plugins.hydra_optuna_sweeper.optuna_sweeper.OptunaSweeper
    storage: null  # in memory; a sqlite URL needs sqlalchemy<2 and alembic<1.15 with optuna 2
    study_name: globaldiff
    n_jobs: 1
    direction: minimize
    n_trials: 20
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: 1234
      n_startup_trials: 5
    params:
      task.module.optimizer.lr: interval(5e-5, 1e-3)
      task.module.cond_drop_prob: choice(0.0, 0.1, 0.2)
      loss.anchor: interval(0.0, 2.0)
      loss.angular: interval(0.0, 2.0)
      loss.latent: choice(0.0, 0.1, 0.2, 0.5)
