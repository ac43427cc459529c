# The project's face branch at model=small's size, trained jointly with the generator.
_target_: globaldiff.models.face.FaceTransformer
num_speakers: 31
width: 128
depth: 1
heads: 4
dropout: 0.1
