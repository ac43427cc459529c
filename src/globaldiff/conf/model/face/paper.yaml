# The project's face branch at model=paper's size, trained jointly with the generator.
_target_: globaldiff.models.face.FaceTransformer
num_speakers: 31
width: 256
depth: 2
heads: 4
dropout: 0.1
