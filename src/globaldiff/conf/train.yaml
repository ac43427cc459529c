# The one config tree of every GlobalDiff stage. Each group below mirrors one swappable part of
# src/globaldiff/ and is instantiated with hydra.utils.instantiate.
#   globaldiff-train                                the quickstart: data, VAE, evaluator, generator,
#                                                   evaluation, results table and a clip (offline)
#   globaldiff-train task=vae                       pretrain the motion VAE (for L_m) on its own
#   globaldiff-train task=generator model=paper representation=local loss.latent=0
#   globaldiff-train -m '+ablation=glob(*)'         the paper's five ablation rows
#   globaldiff-train experiment=paper_all_speakers  the paper's setting (4 GPUs)
# _self_ comes first so that experiment, debug, ablation and hparams_search configs, applied after
# it, override the values below (as in lightning-hydra-template).
defaults:
  - _self_
  - paths: default
  - data: synthetic
  - audio: librosa
  - representation: global
  - model: small
  - loss: default
  - metrics: default
  - pretrain: default
  - task: quickstart
  - trainer: cpu
  - logger: csv
  - callbacks: default
  - optional experiment: null
  - optional debug: null
  - optional hparams_search: null
  # the run and sweep folders of every app (conf/hydra/output/globaldiff.yaml)
  - override hydra/output: globaldiff

seed: 0
# The pretrained MotionVAEModule for L_m (loss.latent > 0): a checkpoint path, or "auto" to build
# it once under pretrain.dir and share it with every job of the same data/model, or "official" for
# the authors' two masked VAEs (official, below) (null: none).
vae_ckpt_path: auto
# The authors' release (docs/official-release.md): repo, a clone of github
# Xiangyue-Zhang/GlobalDiff, where its trained files lie; or a file's own path. vae_ckpt_path=official
# takes L_m's two masked VAEs from it, model/face=official its frozen face model.
official:
  repo: null
  face: null          # Scripts/FM/ckpt/split/SimpleSpeechModel/best.zip (or the best.pt inside)
  masked_vae2: null   # Scripts/VAE/ckpt/split/global/MaskedVAE2-HorizonFlip/best.pt
  masked_vae3: null   # Scripts/VAE/ckpt/split/global/MaskedVAE3-HorizonFlip/best.pt
# The FGD evaluator (task=evaluator) for evaluation: a path, or "auto" as above.
evaluator_ckpt_path: auto
# Resume training from a checkpoint: a path, or "last" for this run directory's last.ckpt (a run
# with no last.ckpt yet starts fresh, so a requeued SLURM job can always pass ckpt_path=last).
ckpt_path: null
# The metric main() returns to a sweeper (Optuna minimises it): set by hparams_search configs.
optimized_metric: null
# Where this run writes: Hydra's output directory (hydra.run.dir / the sweep subdir), a folder of
# ${paths.output_dir}/<run_group>/ (conf/hydra/output/globaldiff.yaml).
run_dir: ${hydra:runtime.output_dir}
run_group: runs/${task.name}
# After training, evaluate the test split once with the best validation checkpoint.
test: false
# Print the composed config at start.
print_config: true
