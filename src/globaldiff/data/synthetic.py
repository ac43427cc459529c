"""A built-in synthetic corpus in BEAT2's exact on-disk layout: speech-like audio, gestures in sync.

``write_synthetic_beat2(out_dir)`` writes a small corpus that the whole pipeline (data loading,
training, evaluation) can run on offline, and from which a model can *learn* something real: the
gestures, head nods, jaw and face follow the audio, and every speaker has a style of their own.

Layout (``out_dir`` is the corpus root, what the real data calls ``beat_english_v2.0.0/``)::

    smplxflame_30/{id}.npz               betas, poses, expressions, trans, model, gender,
                                         mocap_frame_rate: the real keys, dtypes and shapes
    wave16k/{id}.wav                     16 kHz mono IEEE float32, exactly T / 30 s long
    train_test_split.csv                 id,type with type in train / val / test / additional
    rest_joint_position_by_speaker.npz   one (55, 3) float32 array per speaker id (an addition to
                                         the BEAT2 layout; read by ``load_rest_joint_table``)

Ids are ``{speaker}_{name}_0_{k}_{k}``, speakers ``1..N`` with one lowercase name each.

Generative model
----------------
Each speaker ``s`` draws a :class:`SpeakerStyle` from the generator seeded by ``(seed, s)``: voice
pitch, syllable rate, loudness, stress rate, body height, rest posture, gesture amplitude, rhythm
(which onsets get a gesture), handedness and preferred gesture direction, nod strength and face
weights. Pitch, handedness, amplitude and height are spread over the speakers on purpose, so that
even two speakers differ clearly. A second generator, also seeded by the speaker, gives their
standing posture: stance width, toe-out, knee bend, weight-shift and finger-synergy amplitudes,
and a small rest offset for every joint. Each recording ``(s, k)`` then runs two
stages, with generators seeded by ``(seed, s, k, stage)``:

1. **Speech script and audio.** Phrases of 3-12 syllables separated by 0.2-0.8 s pauses. Syllables
   come at the speaker's rate (3-6 per second, jittered); some are stressed (louder, higher). A
   syllable is an optional consonant-like noise burst followed by a voiced vowel: harmonics of a
   pitch contour (speaker f0 with phrase declination, stress rise and jitter) weighted by three
   formant resonances of one of six vowels, under a sharp attack (10 ms) and exponential decay
   envelope that ends in a short silent gap. Pauses hold a -66 dBFS noise floor. Every syllable
   start is therefore a clear, detectable onset (``librosa.onset.onset_detect`` finds them).
2. **Motion at 30 fps**, local axis-angle of the 55 SMPL-X joints built from smooth tracks:

   - a natural standing pose: arms lowered from SMPL-X's T-pose (shoulders about z by -/+ 1.2
     rad), elbows slightly bent so the hands rest beside and in front of the hips, fingers slightly
     curled, feet a little apart and turned out, knees a little bent; idle breathing and slow sway
     on spine, neck and head; the root nearly still;
   - beat gestures: a subset of syllable onsets gets an arm stroke, a Gaussian bump (sd
     0.11-0.15 s) in shoulder flexion, shoulder abduction and elbow flexion (plus wrist flick,
     finger opening and spread, shoulder shrug) *centred on the syllable start*. The hand moves
     out and back along the bump, so its speed has a local minimum (the hand reverses) at the
     onset: the motion beat. Candidates are drawn with the speaker's rhythm (probabilities for
     phrase starts, stressed and other syllables) and accepted by salience under a minimum gap
     (0.45-0.6 s), so stressed syllables win. Which arm(s), how far and in which direction follow
     the speaker's handedness, amplitude and preferred direction. (``librosa`` reports onsets
     about 40 ms after the syllable start, from its STFT framing.);
   - the torso leans in slightly, and slowly, while a phrase is spoken (slowly, so that it does
     not move the hands' speed minima off the onsets);
   - the arms drift continuously (smooth noise, 0.4 s scale), so a stroke's apex is a local
     minimum of a *nonzero* speed, as in motion capture; the torso leans and twists towards the
     gesturing arm with every stroke, so spine, neck and collar joints have beats too (BEAT2's
     BeatAlign ignores minima slower than 0.1 x a joint's mean speed);
   - head nods (neck and head pitch bumps) on stressed syllables;
   - the jaw (rotation about x) opens with the audio envelope, and the first 10 FLAME expression
     coefficients follow the same envelope with per-speaker weights (the other 90 are small
     smooth noise), so the face is predictable from the audio;
   - the legs shift the weight slowly from one to the other (smooth noise, 1 s scale): the
     unloaded knee bends (to at most 0.3 rad, about 0.2 in practice), its hip and ankle flex with
     it by half as much each so the foot stays flat, and the loaded knee straightens (never past
     straight); the hips turn against the pelvis' tilt, so the feet stay put while it moves;
   - the fingers move in synergy, as real hands do: one slow curl component per hand (0.8 s
     scale, 0.06-0.12 rad) curls all five fingers together, draws them together and turns the
     thumb about its axis, on top of the stroke's opening and spread;
   - micro-motion on every joint (its own generator, seeded by ``(seed, s, k, 3)``, so it adds to
     the tracks above without changing them): each joint's rest offset (up to about 0.15 rad per
     axis) and slow smooth noise of about 0.01-0.05 rad on each of its free axes (1 s scale on
     the torso and arms, 0.5-1 s elsewhere), plus noise shared by the three segments of each
     finger. "Free" leaves an axis to its own track where the joint has one: the elbow flexes
     about y only (it gets a forearm twist about x and a carrying angle away from the body about
     z), the jaw opens about x only (it moves a little side to side about y), the knee flexes with
     the weight shift (it gets tibial rotation and a little varus/valgus). The pelvis' rest tilt
     is undone by spine1 (as the lower back does), the spine's rest offsets zigzag (they sum to
     zero) so the chest keeps its place, and the leg noise is mostly about the legs' own axes, so
     the feet turn rather than slide. With rest offsets off the axes, even the diagonal 6D
     channels vary at first order: no local rotation channel is constant (over the datamodule's
     default corpus the smallest standard deviation of the 330 local 6D channels is 1.4e-3;
     before this micro-motion 132 of them were below 1e-3, 104 exactly constant). The noise is
     slow so that it does not move the hands' speed minima off the onsets;
   - every angle track is clipped to a human range (elbows flex one way only, the curl of the
     finger tracks 0..1.5 rad, knees never hyperextend) and then lightly smoothed, so the motion
     has no frame-to-frame jumps.

   The root translation sways by about a centimetre; its height puts the lowest foot joint of
   the speaker's rest skeleton on the floor ``y = 0`` (as in the real data, trans y ~ 1.2-1.35 m).

Rest joints of speaker ``s`` are the built-in neutral SMPL-X rest joints scaled about the pelvis by
the speaker's height factor (0.92-1.08). ``betas`` is a per-speaker code (10 small values, then
zeros), *not* a fitted SMPL-X shape: the rest-joint table is the skeleton of record.

Durations: ``minutes`` is shared evenly by the speakers, speaker 1 counting for 1.15. Each
speaker's time splits 70 / 15 / 15 into train, val and test, each cut into recordings of at most
40 s (lengths jittered by +-10 %), and speaker 1 has one extra recording typed ``additional`` of
15 %. The default (4 speakers, 6 minutes) gives every speaker two train recordings of about 30 s
(239 s of train in all, plus 14 s of additional) and one val and one test recording of about 13 s
(53 s and 51 s of val and test). With ``eval_minutes`` set, val and test instead get about
``eval_minutes`` each, split evenly over the speakers and cut into recordings of at most about
30 s (jittered by +-10 %, from a generator of their own), while train and additional keep exactly
the recordings ``minutes`` gives them: with the datamodule's default ``eval_minutes=4``, every
speaker has two val and two test recordings of 27-33 s, 239 s of val and 228 s of test in all
(447 and 427 rows of 16 frames, for an FGD ruler), and the corpus is about 12.3 minutes long.
Recordings are never shorter than 6 s; :func:`minimum_minutes` and :func:`minimum_eval_minutes`
give the smallest ``minutes`` and ``eval_minutes`` for a speaker count.

:data:`SYNTHETIC_CORPUS_VERSION` names the generator; it is raised with every change that alters the
files written for the same arguments, and the datamodule puts it in the corpus' folder name.

Everything is deterministic for a seed: the same arguments give byte-identical files (the npz
archives carry a fixed timestamp and the WAV header has no time-stamped chunk).
"""

from __future__ import annotations

import math
import os
import struct
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation
from tqdm.auto import tqdm

from ..kinematics import SMPLX_JOINT_NAMES, SMPLX_NUM_JOINTS, Skeleton
from ..utils import atomic_directory

__all__ = [
    "SYNTHETIC_CORPUS_VERSION",
    "SYNTHETIC_SPEAKER_NAMES",
    "SpeakerStyle",
    "minimum_eval_minutes",
    "minimum_minutes",
    "speaker_rest_joints",
    "speaker_style",
    "write_synthetic_beat2",
]

# Version of the generative model and of the corpus plan: raised with every change that alters the
# files written for the same arguments, and part of the datamodule's corpus folder name, so that a
# corpus written by an older generator is never reused by mistake. 2: micro-motion on every joint
# (no constant local rotation channel), leg stance and weight shift, finger synergies, and
# ``eval_minutes``.
SYNTHETIC_CORPUS_VERSION = 2

FPS = 30
SAMPLE_RATE = 16000
# 16000 / 30 is not an integer: frame counts are multiples of 3 so a recording of T frames has
# exactly T * 1600 / 3 samples.
_SAMPLES_PER_3_FRAMES = 1600
MAX_SPEAKERS = 30
MIN_RECORDING_SECONDS = 6.0
MAX_RECORDING_SECONDS = 40.0
# With ``eval_minutes``, val and test recordings are cut at about this length (before the jitter).
EVAL_RECORDING_SECONDS = 30.0
# Share of a speaker's time per split type (additional: speaker 1's extra recording).
_SPLIT_SHARE = {"train": 0.7, "val": 0.15, "test": 0.15, "additional": 0.15}

SYNTHETIC_SPEAKER_NAMES: tuple[str, ...] = (
    "alice", "bruno", "chen", "dana", "emil", "fatima", "gus", "hana", "ivan", "jun",
    "kofi", "lena", "mateo", "nora", "omar", "priya", "quinn", "rosa", "sven", "tara",
    "umar", "vera", "wen", "xavier", "yara", "zane", "amir", "bea", "carlos", "dmitri",
)  # fmt: skip

# Formants (F1, F2, F3) in Hz of six vowels (a, e, i, o, u, schwa) of an adult male voice.
_VOWEL_FORMANTS = np.array(
    [
        [730.0, 1090.0, 2440.0],
        [530.0, 1840.0, 2480.0],
        [270.0, 2290.0, 3010.0],
        [570.0, 840.0, 2410.0],
        [300.0, 870.0, 2240.0],
        [500.0, 1500.0, 2500.0],
    ]
)
_FORMANT_BANDWIDTHS = np.array([90.0, 110.0, 170.0])
_FORMANT_GAINS = np.array([1.0, 0.5, 0.25])
_MAX_HARMONIC_HZ = 3800.0
_NOISE_FLOOR = 5e-4  # -66 dBFS: pauses are "silence-ish", not digital zero

_HANDEDNESS = ("right", "left", "both")
# P(stroke with the left arm, the right arm, both arms) for each handedness.
_HANDEDNESS_PROBABILITIES = {
    "right": (0.1, 0.7, 0.2),
    "left": (0.7, 0.1, 0.2),
    "both": (0.15, 0.15, 0.7),
}
_GOLDEN = 0.6180339887498949

# Joints by name, so the motion code reads as anatomy rather than indices.
_J = {name: index for index, name in enumerate(SMPLX_JOINT_NAMES)}
_FINGERS = ("index", "middle", "pinky", "ring", "thumb")
# How far each finger's knuckle turns when the hand spreads, in units of the spread angle.
_FINGER_SPREAD = {"index": -1.0, "middle": 0.0, "ring": 0.7, "pinky": 1.4}
_FOOT_JOINTS = (_J["left_ankle"], _J["right_ankle"], _J["left_foot"], _J["right_foot"])

# Micro-motion: the small, slow motion real bodies make on every axis of every joint, so that no
# local rotation channel is constant. Per joint group: the bound of a per-speaker rest offset and
# the amplitude of slow smooth noise, each per local axis (x, y, z) in rad, and the noise's
# smoothing sigma in s. A zero leaves an axis to the joint's own track: the pelvis has its own tilt,
# the knee flexes (about x) with the weight shift, the elbow flexes about y only, the jaw opens
# about x only. In the rest frame the arms, hands and fingers lie along x (so x is their twist) and
# the legs along -y (so y is theirs). The noise on the legs is mostly about their own axis, which
# turns a foot in place rather than sliding it.
_Micro = tuple[tuple[float, float, float], tuple[float, float, float], float]
_MICRO_MOTION: dict[str, _Micro] = {
    "pelvis": ((0.12, 0.0, 0.04), (0.0, 0.0, 0.0), 1.0),  # rest tilt, undone by spine1 and hips
    "spine": ((0.03, 0.05, 0.03), (0.015, 0.015, 0.012), 1.0),  # rest: a zigzag, see below
    "neck": ((0.08, 0.06, 0.05), (0.015, 0.015, 0.012), 1.0),
    "head": ((0.06, 0.06, 0.05), (0.015, 0.015, 0.012), 1.0),
    "hip": ((0.0, 0.0, 0.0), (0.01, 0.025, 0.012), 1.0),  # rest: the speaker's stance
    "knee": ((0.0, 0.1, 0.06), (0.0, 0.03, 0.012), 1.0),
    "ankle": ((0.06, 0.08, 0.05), (0.02, 0.03, 0.02), 1.0),
    "foot": ((0.1, 0.1, 0.08), (0.03, 0.03, 0.03), 0.8),  # toes: they move no joint
    "collar": ((0.08, 0.08, 0.0), (0.025, 0.025, 0.01), 1.0),
    "shoulder": ((0.1, 0.0, 0.0), (0.035, 0.01, 0.01), 1.0),  # x: humeral rotation
    "elbow": ((0.15, 0.0, 0.04), (0.05, 0.0, 0.012), 1.0),  # x: forearm twist; z: carrying angle
    "wrist": ((0.1, 0.1, 0.0), (0.04, 0.04, 0.015), 1.0),
    "jaw": ((0.0, 0.06, 0.03), (0.0, 0.025, 0.012), 0.5),  # y: side to side
    "eye": ((0.06, 0.08, 0.04), (0.015, 0.015, 0.015), 0.5),
    "finger": ((0.06, 0.06, 0.08), (0.015, 0.02, 0.025), 0.5),  # per segment
    "thumb": ((0.1, 0.08, 0.1), (0.03, 0.03, 0.03), 0.5),
}
# Per-finger noise (rad per axis) shared by the three segments of a finger, sigma in s.
_FINGER_MICRO, _FINGER_MICRO_SIGMA_S = (0.01, 0.015, 0.02), 0.6


def _micro_group(joint_name: str) -> str:
    """The :data:`_MICRO_MOTION` group of a joint: ``left_index2`` -> ``finger``, ``spine3`` ->
    ``spine``."""
    base = joint_name.removeprefix("left_").removeprefix("right_").rstrip("123")
    return "finger" if base in _FINGER_SPREAD else base


# ---------------------------------------------------------------------------------------- styles
@dataclass(frozen=True)
class SpeakerStyle:
    """Everything that makes one synthetic speaker sound and move like themselves."""

    speaker: int
    name: str
    # voice
    f0_hz: float  # mean pitch, 90-260 Hz across speakers
    formant_scale: float  # vocal-tract length: higher voices have higher formants
    syllables_per_second: float  # 3-6
    stress_probability: float  # share of stressed syllables
    stress_gain: float  # loudness of a stressed syllable relative to an unstressed one
    peak_amplitude: float  # peak of the waveform, 0.3-0.7
    # body
    height_scale: float  # rest joints scaled about the pelvis, 0.92-1.08
    shoulder_lowering: float  # rad about z from the T-pose (arms down)
    elbow_bend: float  # rad, rest flexion of both elbows
    finger_curl: float  # rad, rest curl of the finger joints
    # gestures
    handedness: str  # "right", "left" or "both"
    arm_probabilities: tuple[float, float, float]  # P(left, right, both) of one stroke
    gesture_amplitude: float  # rad of the stroke bump
    gesture_direction: tuple[float, float, float]  # unit (shoulder flex, abduction, elbow flex)
    stroke_width_s: float  # standard deviation of the stroke bump
    p_gesture_phrase_start: float  # rhythm: P(gesture) at a phrase's first syllable ...
    p_gesture_stressed: float  # ... at a stressed syllable ...
    p_gesture_other: float  # ... at any other syllable
    min_gesture_gap_s: float  # no two strokes closer than this
    hand_opening: float  # fingers open (+) or close (-) by this share of the stroke
    nod_amplitude: float  # rad of a head nod on a stressed syllable
    # face
    jaw_gain: float  # rad of jaw opening at full audio envelope
    expression_weights: tuple[float, ...]  # (10,) FLAME coefficients per unit envelope
    betas: tuple[float, ...]  # (10,) speaker code written to the npz
    # posture and micro-motion (from a generator of their own, so the fields above do not depend
    # on them)
    stance_width: float  # rad, abduction of each hip: feet apart
    toe_out: float  # rad, external rotation of each hip: feet turned out
    knee_bend: float  # rad, rest flexion of both knees
    weight_shift: float  # rad of knee flexion per unit of the slow weight shift between the legs
    finger_synergy: float  # rad, amplitude of the slow curl shared by all fingers of a hand
    posture_offsets: tuple[tuple[float, float, float], ...]  # (55,) rest offset per joint, rad


def _rng(seed: int, *keys: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, *keys]))


def speaker_style(seed: int, speaker: int) -> SpeakerStyle:
    """The style of ``speaker`` (1-based) in the corpus of ``seed``.

    Pitch, gesture amplitude and height follow a golden-ratio sequence over the speaker ids (with
    a per-seed offset) and handedness cycles right / left / both, so that any two speakers of a
    corpus differ; everything else is drawn from the generator of ``(seed, speaker)``.
    """
    if not 1 <= speaker <= MAX_SPEAKERS:
        raise ValueError(f"speaker must be between 1 and {MAX_SPEAKERS}, got {speaker}")
    rng = _rng(seed, speaker, 0, 0)
    posture = _rng(seed, speaker, 0, 3)
    offsets = _rng(seed, 0, 0, 1).random(3)  # shared by all speakers of the corpus

    def spread(index: int) -> float:
        return float((offsets[index] + (speaker - 1) * _GOLDEN) % 1.0)

    f0_hz = 90.0 + 170.0 * spread(0)
    handedness = _HANDEDNESS[(speaker - 1 + seed) % 3]
    direction = np.abs(rng.normal([0.6, 0.3, 0.8], 0.35))
    direction = direction / np.linalg.norm(direction)
    return SpeakerStyle(
        speaker=speaker,
        name=SYNTHETIC_SPEAKER_NAMES[speaker - 1],
        f0_hz=f0_hz,
        formant_scale=1.0 + 0.2 * (f0_hz - 90.0) / 170.0,
        syllables_per_second=float(rng.uniform(3.0, 6.0)),
        stress_probability=float(rng.uniform(0.2, 0.4)),
        stress_gain=float(rng.uniform(1.8, 2.5)),
        peak_amplitude=float(rng.uniform(0.3, 0.7)),
        height_scale=0.92 + 0.16 * spread(2),
        shoulder_lowering=float(rng.uniform(1.15, 1.3)),
        elbow_bend=float(rng.uniform(0.3, 0.6)),
        finger_curl=float(rng.uniform(0.2, 0.5)),
        handedness=handedness,
        arm_probabilities=_HANDEDNESS_PROBABILITIES[handedness],
        gesture_amplitude=0.3 + 0.4 * spread(1),
        gesture_direction=tuple(float(d) for d in direction),
        stroke_width_s=float(rng.uniform(0.11, 0.15)),
        p_gesture_phrase_start=float(rng.uniform(0.8, 1.0)),
        p_gesture_stressed=float(rng.uniform(0.75, 1.0)),
        p_gesture_other=float(rng.uniform(0.1, 0.3)),
        min_gesture_gap_s=float(rng.uniform(0.45, 0.6)),
        hand_opening=float(rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 0.6)),
        nod_amplitude=float(rng.uniform(0.04, 0.1)),
        jaw_gain=float(rng.uniform(0.1, 0.2)),
        expression_weights=tuple(
            float(w) for w in rng.choice([-1.0, 1.0], 10) * rng.uniform(0.3, 1.2, 10)
        ),
        betas=tuple(float(b) for b in rng.normal(0.0, 0.5, 10)),
        stance_width=float(posture.uniform(0.03, 0.08)),
        toe_out=float(posture.uniform(0.05, 0.2)),
        knee_bend=float(posture.uniform(0.04, 0.1)),
        weight_shift=float(posture.uniform(0.03, 0.06)),
        finger_synergy=float(posture.uniform(0.06, 0.12)),
        posture_offsets=_posture_offsets(posture),
    )


def _posture_offsets(rng: np.random.Generator) -> tuple[tuple[float, float, float], ...]:
    """Per-joint rest offsets ``(55, 3)``: 60-100 % of the group's bound, either sign, per axis.

    A rest rotation off the axes is what makes the diagonal 6D channels (``R00``, ``R11``) vary at
    first order with the micro-motion noise; about the identity they would vary at second order.
    Two offsets are shaped so as not to move the body: the three spine joints bend in a zigzag
    (the middle one against the others, by their sum) so the chest keeps its place over the pelvis,
    and the elbows' carrying angle turns the forearms away from the body, never into it.
    """
    bounds = np.array([_MICRO_MOTION[_micro_group(name)][0] for name in SMPLX_JOINT_NAMES])
    offsets = bounds * rng.uniform(0.6, 1.0, bounds.shape) * rng.choice([-1.0, 1.0], bounds.shape)
    spine1, spine2, spine3 = _J["spine1"], _J["spine2"], _J["spine3"]
    zigzag = np.sign(offsets[spine1])  # per axis: spine1 and spine3 bend one way, spine2 back
    offsets[spine3] = zigzag * np.abs(offsets[spine3])
    offsets[spine2] = -(offsets[spine1] + offsets[spine3])
    for side, sign in (("left", -1.0), ("right", 1.0)):
        offsets[_J[f"{side}_elbow"], 2] = -sign * abs(offsets[_J[f"{side}_elbow"], 2])
    return tuple(tuple(float(v) for v in row) for row in offsets)


def speaker_rest_joints(style: SpeakerStyle) -> np.ndarray:
    """The speaker's SMPL-X rest joints ``(55, 3)`` float32: the neutral body scaled about the pelvis."""
    neutral = Skeleton.smplx().rest_joints.double().numpy()
    pelvis = neutral[0]
    return (pelvis + style.height_scale * (neutral - pelvis)).astype(np.float32)


def _floor_height(rest_joints: np.ndarray) -> float:
    """Root translation y that puts the lowest foot joint of the rest pose on the floor y = 0."""
    return float(-rest_joints[list(_FOOT_JOINTS), 1].astype(np.float64).min())


# ---------------------------------------------------------------------------------------- plan
@dataclass(frozen=True)
class _Recording:
    recording_id: str
    speaker: int
    take: int
    split: str
    num_frames: int


def minimum_minutes(speakers: int) -> float:
    """Smallest ``minutes`` that gives every recording of a corpus of ``speakers`` at least 6 s.

    Without ``eval_minutes`` that is every speaker's val and test recording (15 % of the speaker's
    time each); with it, speaker 1's ``additional`` recording, which has the same 15 % share, so
    the bound is the same either way.
    """
    _check_speakers(speakers)
    per_speaker_s = MIN_RECORDING_SECONDS / _SPLIT_SHARE["val"]
    return math.ceil(per_speaker_s * (speakers + _SPLIT_SHARE["additional"]) / 60.0 * 100.0) / 100.0


def minimum_eval_minutes(speakers: int) -> float:
    """Smallest ``eval_minutes`` that gives every speaker val and test recordings of >= 6 s."""
    _check_speakers(speakers)
    return math.ceil(MIN_RECORDING_SECONDS * speakers / 60.0 * 100.0 - 1e-9) / 100.0


def _plan_corpus(
    speakers: int, minutes: float, seed: int, eval_minutes: float | None = None
) -> list[_Recording]:
    """Ids, splits and frame counts of every recording.

    Each speaker's share of ``minutes`` splits 70 / 15 / 15 into train / val / test, each part cut
    into recordings of at most 40 s; speaker 1 also gets an ``additional`` recording of 15 %. With
    ``eval_minutes``, val and test instead get ``eval_minutes`` each, split evenly over the speakers
    and cut into recordings of at most about 30 s, while train and additional keep exactly the
    recordings (ids, lengths) they get without it: their length jitter comes from the same
    generator in the same order, and the val/test jitter from a generator of its own.
    """
    budget_s = minutes * 60.0 / (speakers + _SPLIT_SHARE["additional"])
    jitter = _rng(seed, 0, 0, 2)
    eval_jitter = _rng(seed, 0, 0, 3)
    plan = []
    for speaker in range(1, speakers + 1):
        name = SYNTHETIC_SPEAKER_NAMES[speaker - 1]
        parts = ("train", "val", "test", "additional") if speaker == 1 else ("train", "val", "test")
        take = 0
        for split in parts:
            part_s = budget_s * _SPLIT_SHARE[split]
            count = max(1, math.ceil(part_s / MAX_RECORDING_SECONDS))
            lengths = [part_s / count * jitter.uniform(0.9, 1.1) for _ in range(count)]
            if eval_minutes is not None and split in ("val", "test"):
                part_s = eval_minutes * 60.0 / speakers
                # 1e-9: 60 s is two recordings of 30 s, not three of 20 s.
                count = max(1, math.ceil(part_s / EVAL_RECORDING_SECONDS - 1e-9))
                lengths = [part_s / count * eval_jitter.uniform(0.9, 1.1) for _ in range(count)]
            for seconds in lengths:
                take += 1
                seconds = min(max(seconds, MIN_RECORDING_SECONDS), MAX_RECORDING_SECONDS)
                num_frames = 3 * round(seconds * 10.0)  # 0.1 s steps = 3 frames: whole samples
                plan.append(
                    _Recording(
                        f"{speaker}_{name}_0_{take}_{take}", speaker, take, split, num_frames
                    )
                )
    return plan


# ---------------------------------------------------------------------------------------- speech
@dataclass(frozen=True)
class _Script:
    """What was said: one entry per syllable, times in seconds."""

    onsets: np.ndarray  # (S,) syllable start
    durations: np.ndarray  # (S,)
    stressed: np.ndarray  # (S,) bool
    phrase_start: np.ndarray  # (S,) bool, first syllable of a phrase
    phrases: np.ndarray  # (P, 2) start and end of each phrase


def _speech_script(style: SpeakerStyle, duration_s: float, rng: np.random.Generator) -> _Script:
    onsets, durations, stressed, starts, phrases = [], [], [], [], []
    t = rng.uniform(0.3, 0.7)
    mean_syllable = 1.0 / style.syllables_per_second
    while True:
        count = int(rng.integers(3, 13))
        phrase_begin = t
        for index in range(count):
            # Phrase starts are stressed more often, and stressed syllables last longer, as in
            # speech.
            p_stress = style.stress_probability * (2.0 if index == 0 else 1.0)
            is_stressed = rng.random() < p_stress
            length = mean_syllable * rng.uniform(0.75, 1.2) * (1.25 if is_stressed else 1.0)
            if t + length > duration_s - 0.3:
                break
            onsets.append(t)
            durations.append(length)
            stressed.append(is_stressed)
            starts.append(index == 0)
            t += length
        if t > phrase_begin:
            phrases.append((phrase_begin, t))
        t += rng.uniform(0.2, 0.8)
        if t + 2 * mean_syllable > duration_s - 0.3:
            break
    return _Script(
        onsets=np.array(onsets),
        durations=np.array(durations),
        stressed=np.array(stressed, dtype=bool),
        phrase_start=np.array(starts, dtype=bool),
        phrases=np.array(phrases).reshape(-1, 2),
    )


def _synthesize_speech(
    style: SpeakerStyle, script: _Script, num_samples: int, rng: np.random.Generator
) -> np.ndarray:
    """Waveform ``(num_samples,)`` float32 at 16 kHz for the syllables of ``script``."""
    wave = np.zeros(num_samples)
    phrase_of = np.searchsorted(script.phrases[:, 0], script.onsets, side="right") - 1
    for i, (onset, length) in enumerate(zip(script.onsets, script.durations, strict=True)):
        begin = round(onset * SAMPLE_RATE)
        n = min(round(length * SAMPLE_RATE), num_samples - begin)
        local_t = np.arange(n) / SAMPLE_RATE
        phrase_begin, phrase_end = script.phrases[phrase_of[i]]
        # Intonation: declination over the phrase, a rise on stress, a small slope per syllable.
        progress = (onset - phrase_begin) / max(phrase_end - phrase_begin, 1e-3)
        f0_start = style.f0_hz * (1.1 - 0.2 * progress) * (1.12 if script.stressed[i] else 1.0)
        slope = rng.uniform(-0.08, 0.05)
        jitter_phase = rng.uniform(0.0, 2 * np.pi)
        f0 = f0_start * (1.0 + slope * local_t / length)
        f0 = f0 * (1.0 + 0.01 * np.sin(2 * np.pi * 5.5 * local_t + jitter_phase))
        f0 = f0 * (1.0 + 0.004 * rng.standard_normal(n))  # cycle-to-cycle jitter
        phase = 2 * np.pi * np.cumsum(f0) / SAMPLE_RATE
        # Harmonic weights: three formant resonances of this syllable's vowel, gently tilted.
        formants = _VOWEL_FORMANTS[rng.integers(len(_VOWEL_FORMANTS))] * style.formant_scale
        formants = formants * rng.uniform(0.95, 1.05, 3)
        harmonics = np.arange(1, int(_MAX_HARMONIC_HZ // f0_start) + 1)
        frequency = harmonics[:, None] * f0_start
        resonance = _FORMANT_GAINS / (1.0 + ((frequency - formants) / _FORMANT_BANDWIDTHS) ** 2)
        weights = resonance.sum(axis=1) / harmonics**0.5
        voiced = weights @ np.sin(harmonics[:, None] * phase[None, :])
        # Envelope: 10 ms attack, exponential decay, fade out, then a short silent gap, so each
        # syllable start is a sharp rise in energy (the onset).
        voiced_length = 0.78 * length
        attack = np.clip(local_t / 0.010, 0.0, 1.0) ** 2
        decay = np.exp(-local_t / (0.45 * voiced_length))
        fade = np.clip((voiced_length - local_t) / (0.3 * voiced_length), 0.0, 1.0)
        envelope = attack * decay * np.sin(0.5 * np.pi * fade) ** 2
        gain = rng.uniform(0.9, 1.05) * (style.stress_gain if script.stressed[i] else 1.0)
        syllable = gain * envelope * voiced / weights.sum()
        if rng.random() < 0.6:  # a consonant-like burst of high-passed noise at the attack
            burst_n = min(n, round(rng.uniform(0.012, 0.03) * SAMPLE_RATE))
            burst = np.diff(rng.standard_normal(burst_n + 1))
            burst *= np.exp(-np.arange(burst_n) / (0.3 * burst_n)) * 0.15 * gain
            syllable[:burst_n] += burst
        wave[begin : begin + n] += syllable
    wave *= style.peak_amplitude / np.abs(wave).max()
    wave += _NOISE_FLOOR * rng.standard_normal(num_samples)
    return wave.astype(np.float32)


def _frame_envelope(wave: np.ndarray, num_frames: int, peak: float) -> np.ndarray:
    """Loudness per 30 fps frame ``(T,)`` in [0, 1]: RMS over each frame's samples, compressed."""
    bounds = (np.arange(num_frames) * _SAMPLES_PER_3_FRAMES) // 3
    squared = wave.astype(np.float64) ** 2
    counts = np.diff(np.append(bounds, len(wave)))
    rms = np.sqrt(np.add.reduceat(squared, bounds) / counts)
    envelope = np.clip(rms / (0.3 * peak), 0.0, 1.0) ** 0.7
    return gaussian_filter1d(envelope, 1.0, mode="nearest")


# ---------------------------------------------------------------------------------------- motion
def _smooth_noise(rng: np.random.Generator, shape: tuple[int, ...], sigma_frames: float):
    """Gaussian-filtered white noise along axis 0 with unit standard deviation, ``shape``."""
    pad = int(4 * sigma_frames)
    raw = rng.standard_normal((shape[0] + 2 * pad, *shape[1:]))
    smooth = gaussian_filter1d(raw, sigma_frames, axis=0, mode="wrap")[pad : pad + shape[0]]
    return smooth * math.sqrt(2.0 * math.sqrt(math.pi) * sigma_frames)  # undo the variance loss


def _bumps(t: np.ndarray, centers: np.ndarray, heights: np.ndarray, width: float) -> np.ndarray:
    """Sum of Gaussian bumps ``(T,)``: zero velocity, hence the hand's reversal, at each centre."""
    if len(centers) == 0:
        return np.zeros_like(t)
    return np.exp(-0.5 * ((t[:, None] - centers[None, :]) / width) ** 2) @ heights


def _limited(track: np.ndarray, low: float, high: float) -> np.ndarray:
    """Clip an angle track to a joint's range, then smooth the kinks the clip made.

    A Gaussian filter is a convex combination of samples, so the result stays inside the range.
    """
    return gaussian_filter1d(np.clip(track, low, high), 1.0, axis=0, mode="nearest")


def _axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    """Rotations ``(T, 3, 3)`` about coordinate axis ``axis`` (0 = x, 1 = y, 2 = z) by ``angle``."""
    vector = np.zeros((*angle.shape, 3))
    vector[..., axis] = angle
    return _matrices(vector)


def _matrices(axis_angle: np.ndarray) -> np.ndarray:
    """Axis-angle ``(..., 3)`` -> rotation matrices ``(..., 3, 3)``, as the kinematics computes."""
    flat = Rotation.from_rotvec(axis_angle.reshape(-1, 3)).as_matrix()
    return flat.reshape(*axis_angle.shape[:-1], 3, 3)


def _axis_angles(matrices: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` -> axis-angle ``(..., 3)``, angle in ``[0, pi]``.

    SciPy rather than the torch kinematics only for speed (the same convention, equal to 1e-10).
    """
    flat = Rotation.from_matrix(matrices.reshape(-1, 3, 3)).as_rotvec()
    return flat.reshape(*matrices.shape[:-2], 3)


def _micro_motion(style: SpeakerStyle, num_frames: int, rng: np.random.Generator) -> np.ndarray:
    """Rotations ``(T, 55, 3, 3)`` to apply after each joint's own rotation.

    Each is the joint's rest offset and slow smooth noise on all of its free axes
    (:data:`_MICRO_MOTION`); finger segments add noise shared by the three segments of a finger.
    """
    vectors = np.empty((num_frames, SMPLX_NUM_JOINTS, 3))
    for joint, name in enumerate(SMPLX_JOINT_NAMES):
        _, amplitude, sigma_s = _MICRO_MOTION[_micro_group(name)]
        noise = _smooth_noise(rng, (num_frames, 3), sigma_s * FPS)
        vectors[:, joint] = np.array(style.posture_offsets[joint]) + np.array(amplitude) * noise
    for side in ("left", "right"):
        for finger in _FINGERS:
            shared = _smooth_noise(rng, (num_frames, 3), _FINGER_MICRO_SIGMA_S * FPS)
            for segment in (1, 2, 3):
                vectors[:, _J[f"{side}_{finger}{segment}"]] += np.array(_FINGER_MICRO) * shared
    return _matrices(vectors)


def _select_gestures(style: SpeakerStyle, script: _Script, rng: np.random.Generator):
    """Stroke times ``(G,)``, arm ``(G,)`` (0 left, 1 right, 2 both), heights ``(G, 3)``.

    Heights are the stroke's (shoulder flexion, abduction, elbow flexion) amplitude in rad. Each
    syllable is a candidate with the speaker's probability for its kind (phrase start, stressed,
    other); candidates are then accepted in order of salience, each only if no stroke already
    accepted lies within the speaker's minimum gap, so a weak syllable never blocks a stressed
    one that follows it.
    """
    salience = np.where(script.phrase_start, 2, np.where(script.stressed, 1, 0))
    probability = np.choose(
        salience, [style.p_gesture_other, style.p_gesture_stressed, style.p_gesture_phrase_start]
    )
    candidates = np.flatnonzero(rng.random(len(script.onsets)) < probability)
    accepted: list[int] = []
    for index in candidates[np.argsort(-salience[candidates], kind="stable")]:
        if all(
            abs(script.onsets[index] - script.onsets[a]) >= style.min_gesture_gap_s
            for a in accepted
        ):
            accepted.append(int(index))
    accepted.sort()
    times = script.onsets[accepted]
    arms = rng.choice(3, size=len(accepted), p=style.arm_probabilities)
    direction = np.abs(
        np.array(style.gesture_direction) + rng.normal(0.0, 0.15, (len(accepted), 3))
    )
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    amplitude = style.gesture_amplitude * np.where(salience[accepted] > 0, 1.0, 0.6)
    amplitude = amplitude * rng.uniform(0.8, 1.2, len(accepted))
    return times, arms, amplitude[:, None] * direction


def _synthesize_motion(
    style: SpeakerStyle,
    script: _Script,
    envelope: np.ndarray,
    rest_joints: np.ndarray,
    rng: np.random.Generator,
    micro_rng: np.random.Generator,
) -> dict[str, np.ndarray]:
    """Poses ``(T, 165)`` float32, trans ``(T, 3)`` and expressions ``(T, 100)`` float64.

    ``rng`` drives the gestures, posture tracks, root and face; ``micro_rng`` the micro-motion, leg
    weight shift and finger synergy, so that these add to the other tracks without changing them.
    """
    num_frames = len(envelope)
    t = np.arange(num_frames) / FPS
    rot = np.broadcast_to(np.eye(3), (num_frames, SMPLX_NUM_JOINTS, 3, 3)).copy()

    # Speaking or not, slowly: the torso leans in a little while a phrase is spoken. Slow on
    # purpose: a fast posture change would shift the hand's speed minima off the onsets.
    speaking = np.zeros(num_frames)
    for begin, end in script.phrases:
        speaking[(t >= begin - 0.2) & (t < end + 0.2)] = 1.0
    speaking = gaussian_filter1d(speaking, 0.5 * FPS, mode="nearest")

    times, arms, heights = _select_gestures(style, script, rng)
    width = style.stroke_width_s
    stressed_onsets = script.onsets[script.stressed]
    nods = _bumps(t, stressed_onsets, np.full(len(stressed_onsets), style.nod_amplitude), 0.09)
    # Finger synergy: one slow curl component per hand drives all of its fingers together.
    synergy = style.finger_synergy * _smooth_noise(micro_rng, (num_frames, 2), 0.8 * FPS)
    for hand, (side, sign) in enumerate((("left", -1.0), ("right", 1.0))):
        # sign: rotations about y and z mirror between the sides (x-axis rotations do not).
        uses = (arms == (0 if side == "left" else 1)) | (arms == 2)
        flex_stroke, abduct_stroke, elbow_stroke = (
            _bumps(t, times[uses], heights[uses, c], width) for c in range(3)
        )
        stroke = flex_stroke + abduct_stroke + elbow_stroke  # how far out the stroke is, rad
        # Arms never stop dead: a continuous drift keeps the hand moving through each stroke's
        # apex, so the apex is a local *minimum* of a nonzero speed, as in mocap, and survives
        # the BEAT2 BeatAlign threshold (minima slower than 0.1 x the joint's mean speed are
        # discarded there).
        idle = 0.06 * _smooth_noise(rng, (num_frames, 3), 0.4 * FPS)
        flexion = _limited(0.15 + flex_stroke + idle[:, 0], -0.3, 1.6)
        lowering = _limited(style.shoulder_lowering - 0.5 * abduct_stroke + idle[:, 1], 0.6, 1.4)
        elbow = _limited(style.elbow_bend + elbow_stroke + idle[:, 2], 0.05, 2.2)
        wrist = _limited(0.1 + 0.4 * stroke, -0.6, 1.0)
        shrug = 0.03 + 0.1 * stroke
        # Shoulder: lower the T-pose arm about z, then swing it forward about the collar's x.
        rot[:, _J[f"{side}_shoulder"]] = _axis_rotation(0, -flexion) @ _axis_rotation(
            2, sign * lowering
        )
        rot[:, _J[f"{side}_collar"]] = _axis_rotation(2, -sign * shrug)
        rot[:, _J[f"{side}_elbow"]] = _axis_rotation(1, sign * elbow)  # flexes forward only
        rot[:, _J[f"{side}_wrist"]] = _axis_rotation(2, sign * wrist)  # towards the palm
        # Fingers curl about z towards the palm; strokes open (or close) the hand and spread it,
        # and the synergy curls all fingers together (a closing hand also draws them together).
        curl = _limited(
            style.finger_curl * (1.0 - style.hand_opening * stroke) + synergy[:, hand], 0.0, 1.5
        )
        spread = 0.2 * stroke - 0.3 * synergy[:, hand]
        for finger in _FINGERS:
            for segment, share in zip((1, 2, 3), (1.0, 1.1, 0.8), strict=True):
                angle = np.zeros((num_frames, 3))
                if finger == "thumb":
                    # The thumb points forward: it curls less, and folds in towards the index
                    # finger (about y) more than it bends towards the palm (about z).
                    # It turns about its own axis (x) as it opposes the closing fingers.
                    angle[:, 0] = 0.3 * synergy[:, hand]
                    angle[:, 1] = -sign * 0.5 * share * curl
                    angle[:, 2] = sign * 0.2
                else:
                    angle[:, 2] = sign * share * curl
                    if segment == 1:  # knuckles fan out about y, index forward, pinky back
                        angle[:, 1] = -sign * _FINGER_SPREAD[finger] * spread
                rot[:, _J[f"{side}_{finger}{segment}"]] = _matrices(angle)

    # Spine: breathing, slow sway, a slight lean in while speaking; neck and head nod on stress.
    breathing = np.sin(2 * np.pi * rng.uniform(0.2, 0.3) * t + rng.uniform(0, 2 * np.pi))
    sway = _smooth_noise(rng, (num_frames, 3, 3), 0.5 * FPS)
    # The torso takes part in every stroke: a lean forward and a twist towards the gesturing arm,
    # peaking at the onset, so the spine, neck and collar joints have beats too.
    side = np.select([arms == 0, arms == 1], [-1.0, 1.0], 0.0)
    strength = np.linalg.norm(heights, axis=1) / max(style.gesture_amplitude, 1e-6)
    lean = _bumps(t, times, 0.04 * strength, width)
    twist = _bumps(t, times, 0.05 * side * strength, width)
    for k, joint in enumerate(("spine1", "spine2", "spine3")):
        angle = np.stack(
            [
                0.01 * breathing + 0.02 * speaking + 0.03 * sway[:, k, 0] + lean,
                0.03 * sway[:, k, 1] + twist,
                0.02 * sway[:, k, 2],
            ],
            axis=-1,
        )
        rot[:, _J[joint]] = _matrices(angle)
    look = _smooth_noise(rng, (num_frames, 2, 3), 1.5 * FPS)
    for k, (joint, share) in enumerate((("neck", 0.4), ("head", 0.6))):
        angle = np.stack(
            [
                _limited(share * nods + 0.03 * look[:, k, 0], -0.5, 0.6),  # +x pitches down
                0.06 * look[:, k, 1],
                0.02 * look[:, k, 2],
            ],
            axis=-1,
        )
        rot[:, _J[joint]] = _matrices(angle)
    gaze = 0.03 * _smooth_noise(rng, (num_frames, 3), 0.5 * FPS)
    rot[:, _J["left_eye"]] = rot[:, _J["right_eye"]] = _matrices(gaze)
    jaw = _limited(0.02 + style.jaw_gain * envelope, 0.0, 0.4)  # +x opens the mouth
    rot[:, _J["jaw"]] = _axis_rotation(0, jaw)

    # Root: a fixed facing per recording, tiny sway.
    yaw = rng.uniform(-0.15, 0.15)
    tilt = _smooth_noise(rng, (num_frames, 3), 0.5 * FPS) * np.array([0.02, 0.03, 0.02])
    tilt[:, 0] += 0.5 * lean  # the pelvis follows the lean a little
    rot[:, _J["pelvis"]] = _axis_rotation(1, np.full(num_frames, yaw)) @ _matrices(tilt)
    # Every joint gets its rest offset and slow micro-motion on all of its free axes (applied
    # last, after each joint's own rotation). The pelvis' rest tilt is undone by spine1 above it
    # (as the lower back does), so the upper body stands as it did.
    micro = _micro_motion(style, num_frames, micro_rng)
    pelvis_offset = micro[:, _J["pelvis"]]
    rot[:, _J["spine1"]] = np.swapaxes(pelvis_offset, -1, -2) @ rot[:, _J["spine1"]]
    # Legs: the speaker's stance (feet apart and turned out, knees a little bent) and a slow weight
    # shift between the legs: the unloaded knee bends, its hip and ankle flex with it by half as
    # much each so that the foot stays flat, and the loaded knee straightens (never past
    # straight). The hips turn against the pelvis' tilt and rest offset, so the feet stay put.
    weight = _smooth_noise(micro_rng, (num_frames,), 1.0 * FPS)  # > 0: onto the right leg
    facing = _axis_rotation(1, np.full(num_frames, yaw))
    pelvis = rot[:, _J["pelvis"]] @ pelvis_offset  # its final local rotation
    counter_tilt = np.swapaxes(pelvis, -1, -2) @ facing  # the legs face the root's way, untilted
    for side, sign in (("left", -1.0), ("right", 1.0)):
        knee = _limited(style.knee_bend - sign * style.weight_shift * weight, 0.0, 0.3)
        hip = np.stack(
            [
                -0.5 * knee,  # -x flexes the hip (the thigh forward)
                np.full(num_frames, -sign * style.toe_out),
                np.full(num_frames, -sign * style.stance_width),
            ],
            axis=-1,
        )
        ankle = np.stack(
            [-0.5 * knee, np.zeros(num_frames), np.full(num_frames, sign * style.stance_width)],
            axis=-1,
        )
        rot[:, _J[f"{side}_hip"]] = counter_tilt @ _matrices(hip)
        rot[:, _J[f"{side}_knee"]] = _axis_rotation(0, knee)  # +x flexes the knee
        rot[:, _J[f"{side}_ankle"]] = _matrices(ankle)
    rot = rot @ micro

    poses = _axis_angles(rot).reshape(num_frames, -1)
    trans = np.empty((num_frames, 3))
    trans[:, [0, 2]] = rng.uniform(-0.05, 0.05, 2) + 0.01 * _smooth_noise(
        rng, (num_frames, 2), 2 * FPS
    )
    trans[:, 1] = _floor_height(rest_joints) + 0.001 * _smooth_noise(rng, (num_frames,), FPS)

    expressions = 0.05 * _smooth_noise(rng, (num_frames, 100), 0.3 * FPS)
    expressions[:, :10] *= 0.4
    expressions[:, :10] += envelope[:, None] * np.array(style.expression_weights)
    return {
        "poses": poses.astype(np.float32),
        "trans": trans,
        "expressions": expressions,
    }


def _synthesize_recording(
    seed: int, recording: _Recording, style: SpeakerStyle, rest_joints: np.ndarray
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The npz fields and the waveform ``(T * 1600 / 3,)`` float32 of one recording."""
    num_samples = recording.num_frames * _SAMPLES_PER_3_FRAMES // 3
    speech_rng = _rng(seed, recording.speaker, recording.take, 1)
    motion_rng = _rng(seed, recording.speaker, recording.take, 2)
    micro_rng = _rng(seed, recording.speaker, recording.take, 3)
    script = _speech_script(style, recording.num_frames / FPS, speech_rng)
    wave = _synthesize_speech(style, script, num_samples, speech_rng)
    envelope = _frame_envelope(wave, recording.num_frames, style.peak_amplitude)
    motion = _synthesize_motion(style, script, envelope, rest_joints, motion_rng, micro_rng)
    betas = np.zeros(300, dtype=np.float32)
    betas[:10] = style.betas
    fields = {
        "betas": betas,
        "poses": motion["poses"],
        "expressions": motion["expressions"],
        "trans": motion["trans"],
        "model": np.array("smplx2020"),
        "gender": np.array("neutral"),
        "mocap_frame_rate": np.array(FPS, dtype=np.int32),
    }
    return fields, wave


# ---------------------------------------------------------------------------------------- files
def _write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """``np.savez`` with a fixed member timestamp, so equal arrays give byte-identical files."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as archive:
        for key, array in arrays.items():
            member = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            with archive.open(member, "w", force_zip64=True) as stream:
                np.lib.format.write_array(stream, np.asanyarray(array), allow_pickle=False)


def _write_float_wav(path: Path, samples: np.ndarray) -> None:
    """Mono IEEE-float32 WAV at 16 kHz with the same 44-byte header as BEAT2's wave16k files.

    Written by hand because libsndfile adds a PEAK chunk holding the write time, which would
    make two runs differ byte for byte; soundfile and librosa read this file as 'FLOAT'.
    """
    data = np.ascontiguousarray(samples, dtype="<f4").tobytes()
    header = b"RIFF" + struct.pack("<I", 36 + len(data)) + b"WAVE"
    header += b"fmt " + struct.pack("<IHHIIHH", 16, 3, 1, SAMPLE_RATE, 4 * SAMPLE_RATE, 4, 32)
    header += b"data" + struct.pack("<I", len(data))
    path.write_bytes(header + data)


def _looks_like_corpus(folder: Path) -> bool:
    return (folder / "train_test_split.csv").exists() or (folder / "smplxflame_30").is_dir()


def _check_target(out_dir: Path, overwrite: bool) -> None:
    if not out_dir.exists():
        return
    if not out_dir.is_dir():
        raise FileExistsError(f"{out_dir} exists and is not a folder; choose another out_dir")
    if not any(out_dir.iterdir()):
        return
    if not overwrite:
        raise FileExistsError(
            f"{out_dir} exists and is not empty; pass overwrite=True to replace it"
        )
    if not _looks_like_corpus(out_dir):
        # overwrite deletes the folder: refuse unless it is a corpus, so a mistyped path (a home
        # folder, a project root) is never wiped.
        raise FileExistsError(
            f"{out_dir} is not empty and does not look like a BEAT2 corpus (no "
            "train_test_split.csv or smplxflame_30/); refusing to replace it even with "
            "overwrite=True"
        )


def _check_speakers(speakers: int) -> None:
    if isinstance(speakers, bool) or not isinstance(speakers, int | np.integer):
        raise TypeError(f"speakers must be an integer, got {speakers!r}")
    if not 1 <= speakers <= MAX_SPEAKERS:
        raise ValueError(f"speakers must be between 1 and {MAX_SPEAKERS}, got {speakers}")


def _check_minutes(name: str, value: float, least: float, speakers: int, needs: str) -> None:
    """``value`` (minutes) is a finite number of at least ``least``; ``needs`` says why."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
        raise TypeError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a positive number, got {value}")
    if value < least:
        raise ValueError(
            f"{name}={value:g} is too short for {speakers} speakers: {needs}, so use "
            f"{name} >= {least:g}"
        )


def _check_arguments(
    speakers: int, minutes: float, seed: int, eval_minutes: float | None = None
) -> None:
    _check_speakers(speakers)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    _check_minutes(
        "minutes", minutes, minimum_minutes(speakers), speakers,
        f"each needs a train, a val and a test recording of at least {MIN_RECORDING_SECONDS:g} s "
        "(plus speaker 1's additional one)",
    )  # fmt: skip
    if eval_minutes is not None:
        _check_minutes(
            "eval_minutes", eval_minutes, minimum_eval_minutes(speakers), speakers,
            f"each needs a val and a test recording of at least {MIN_RECORDING_SECONDS:g} s",
        )  # fmt: skip


def write_synthetic_beat2(
    out_dir: str | os.PathLike[str],
    speakers: int = 4,
    minutes: float = 6.0,
    seed: int = 0,
    overwrite: bool = False,
    progress: bool = True,
    eval_minutes: float | None = None,
) -> Path:
    """Write a synthetic BEAT2 corpus of ``speakers`` speakers and about ``minutes`` of speech.

    ``eval_minutes`` (default ``None``: off) gives val and test about ``eval_minutes`` each, over
    all speakers, in recordings of at most about 30 s, and leaves train and additional exactly as
    ``minutes`` makes them; the corpus is then about ``minutes * (0.7 speakers + 0.15) /
    (speakers + 0.15) + 2 eval_minutes`` long (the built-in corpus of the datamodule uses 4).

    ``out_dir`` becomes the corpus root (the layout of ``beat_english_v2.0.0/``: see the module
    docstring). The corpus is built in a hidden sibling folder and renamed onto ``out_dir`` only
    when complete, so ``out_dir`` never holds a partial corpus. An existing non-empty ``out_dir``
    raises ``FileExistsError`` unless ``overwrite=True``, which replaces it if it is a corpus.
    Returns ``out_dir`` as a ``Path``.
    """
    _check_arguments(speakers, minutes, seed, eval_minutes)
    speakers, seed = int(speakers), int(seed)
    eval_minutes = None if eval_minutes is None else float(eval_minutes)
    out_dir = Path(out_dir)
    _check_target(out_dir, overwrite)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    plan = _plan_corpus(speakers, float(minutes), seed, eval_minutes)
    styles = {s: speaker_style(seed, s) for s in range(1, speakers + 1)}
    rest_joints = {s: speaker_rest_joints(style) for s, style in styles.items()}

    with atomic_directory(out_dir, replace=overwrite) as staging:
        (staging / "smplxflame_30").mkdir()
        (staging / "wave16k").mkdir()
        with tqdm(plan, desc="synthetic BEAT2", unit="recording", disable=not progress) as bar:
            for recording in bar:
                speaker = recording.speaker
                fields, wave = _synthesize_recording(
                    seed, recording, styles[speaker], rest_joints[speaker]
                )
                _write_npz(staging / "smplxflame_30" / f"{recording.recording_id}.npz", fields)
                _write_float_wav(staging / "wave16k" / f"{recording.recording_id}.wav", wave)
        rows = "".join(f"{r.recording_id},{r.split}\n" for r in plan)
        (staging / "train_test_split.csv").write_text("id,type\n" + rows, encoding="utf-8")
        _write_npz(
            staging / "rest_joint_position_by_speaker.npz",
            {str(s): joints for s, joints in rest_joints.items()},
        )
        _check_target(out_dir, overwrite)  # again: the folder may have changed while we wrote
    return out_dir
