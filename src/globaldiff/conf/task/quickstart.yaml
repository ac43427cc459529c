# The main job (globaldiff-train with no arguments): on the built-in synthetic corpus, offline,
# build the data, take (or build) the VAE and the evaluator, train the generator, evaluate the
# validation and test splits, write results.json / results.md and render a clip.
defaults:
  - generator
  - _self_

name: quickstart
evaluate_splits: [val, test]
render_clip: true
module:
  # The CPU budget setting (named in every results.json as its normaliser): at the quickstart's
  # 1000 steps the official raw frames leave a model that barely moves (Diversity 0.034x the
  # data's, docs/official-recipe.md "Raw frames ..."); per-channel normalised frames reach the
  # goals at the same budget. experiment=paper_* keep the official raw frames, and
  # experiment=ablation_synthetic the raw frames its published table was measured with.
  motion_normalization: channel
