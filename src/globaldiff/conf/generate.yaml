# globaldiff-generate ckpt_path=<generator ckpt> audio=speech.wav speaker=2 out_dir=out
#   audio=  a speech file (wav/flac/mp3/ogg, any rate, mono or stereo) or a folder of them;
#           on this command line "audio=" always means the speech (the encoder comes from the
#           checkpoint), and is stored as the key speech_path.
# Writes out_dir/<name>.npz (BEAT2 format) and out_dir/<name>.mp4 (skeleton video with the speech).
defaults:
  - _self_
  - paths: default
  # the run and sweep folders of every app (conf/hydra/output/globaldiff.yaml)
  - override hydra/output: globaldiff

ckpt_path: ???
speech_path: ???
speaker: ???
out_dir: ${paths.output_dir}/generated
# What to write: npz (BEAT2), bvh (globaldiff-export's BVH, in cm), glb (glTF 2.0 binary, in m),
# on the speaker's body, or several: format=[npz,bvh,glb].
format: [npz]
# The skeleton video (MP4 with the speech muxed in); false writes only the npz.
render: true
# Also an animated GIF (15 fps, half size).
gif: false
seed: 0
# Solver steps and guidance (null: the checkpoint's own) and sampling precision: "32", "bf16", or
# "auto" (bf16 where the CPU has bf16 units, AVX512-BF16 or AMX, or the GPU supports it; else 32).
steps: null
guidance_scale: null
precision: auto
# Other generation settings than the checkpoint's (null: its own), as in globaldiff-eval.
sampling:
  smoothing_window: null     # 0: no window filter (7: the official one)
  smoothing_polyorder: null
  join: null                 # average (official) or crossfade
  solver: null               # reinterpolate (official), midpoint or euler
  seed_blend: null           # 0.5 (official), 0: off
  use_ema: null              # false: the trained weights instead of their moving average
# A BEAT2 npz whose first 8 frames seed the first window (and whose betas go into the output);
# null: the training mean pose and neutral betas.
seed_npz: null
# The audio encoder, for checkpoints that do not record theirs (a conf/audio config); null: saved.
audio_encoder: null
# In batch mode, skip unreadable, too-short or silent files (listed at the end) instead of stopping.
skip_bad_files: false
device: cpu
progress: true
print_config: false
run_dir: ${hydra:runtime.output_dir}
run_group: generate
# A checkpoint of the official training script (ckpt_path=<its epoch_N>) reads the expressions of
# the authors' face model: found beside it (../SimpleSpeechModel/best.zip), in repo (a clone of
# github Xiangyue-Zhang/GlobalDiff), or at face (docs/official-release.md). heads: its network's
# (the weights do not record them; null: the official 8).
official:
  repo: null
  face: null
  heads: null
