# The authors' frozen face model (SimpleSpeechModel, released as
# Scripts/FM/ckpt/split/SimpleSpeechModel/best.zip): its expressions feed both streams, as in
# TrainFixedExpressions.py (docs/official-recipe.md, row 9). It reads raw 1024-d audio features
# (audio=wavlm) and is not trained. The file: official.face=<best.zip or best.pt>, or found in
# official.repo=<a clone of github Xiangyue-Zhang/GlobalDiff>.
_target_: globaldiff.models.official.load_official_face_model
path: ${official.face}
repo: ${official.repo}
