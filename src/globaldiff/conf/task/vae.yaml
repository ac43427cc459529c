# Pretrain the multi-scale motion VAE whose frozen encoder gives the latent constraint L_m.
name: vae
monitor: val/loss
# The official VAEs train on mirrored windows (HorizonFlip); the generator does not.
data_overrides:
  mirror_prob: 0.5
module:
  _target_: globaldiff.lightning.vae_module.MotionVAEModule
  optimizer:
    _target_: torch.optim.AdamW
    _partial_: true
    lr: 2.0e-4
    weight_decay: 0.0
  kl_weight: 1.0e-4
  kl_warmup_steps: 1000
  mask_prob: 0.8           # the official masked VAEs replace 80% of the input frames
  input_normalization: none   # raw global 6D + translation, as the official VAEs read them
  recon_weight: 1.0
  velocity_weight: 1.0
  position_weight: 1.0
