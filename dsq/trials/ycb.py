"""Real sizes and masses of the thesis's Table 4.3 grasping objects, from the YCB object set.

Each Table 4.3 object is matched to one object of the YCB object and model set (Calli et al.,
"Benchmarking in manipulation research: the YCB object and model set and benchmarking
protocols", IEEE Robotics & Automation Magazine 22(3), 2015) and :data:`REFERENCES` holds
that object's outer dimensions and mass. The trial instances
(:func:`dsq.trials.trial_objects.thesis_instances`) are drawn to these sizes (±10 %) and
get these masses exactly.

Where the numbers come from (each entry's ``source`` names its own):

- **Masses**: the YCB paper's object table (Calli et al. 2015, p. 43), as transcribed into
  DeepMind's dm_robotics YCB props (``google-deepmind/dm_robotics``,
  ``py/manipulation/props/ycb_objects/ycb_object.py``, "Source: Calli 2015 ... pg. 43").
- **Dimensions**: the axis-aligned bounding box of the official YCB ``google_16k`` scan of
  the object, as listed in ManiSkill2's YCB model table (``haosulab/ManiSkill``,
  ``mani_skill2/assets/mani_skill2_ycb/info_pick_v0.json``, commit 55876d8, field ``bbox``:
  the full size is ``max - min``), rounded to 0.1 mm. A scan's box is the box of the mesh as
  stored, so for a rotationally symmetric object (a ball, the Rubik's cube, the screwdriver)
  the sides differ by scan noise; those take the mean of the symmetric sides so that a ball
  stays a ball. For the mug the stored scan is turned about its vertical axis, so its box
  (81.5 × 94.9 × 107.0 mm) is not height × diameter × handle reach; the instances follow the
  box as given.
- **Chips can**: YCB ships no ``google_16k`` scan of it and its TSDF reconstruction
  overestimates the diameter (84-86 mm), so the paper's nominal 75 × 250 mm is used.
- **Dumbbell**: YCB has none. The mass is the common 1 lb (0.45359237 kg by definition of
  the avoirdupois pound) aerobic dumbbell; no published product dimensions were found, so
  the size is the project's earlier Table 4.3 size (60 × 60 × 180 mm), unsourced.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class YcbReference:
    """The real object a Table 4.3 object stands for: its ``name`` (YCB name, or the product
    for objects YCB lacks), ``ycb_id`` (e.g. ``"048_hammer"``; ``""`` when not in YCB),
    ``extents_m`` (3,) outer dimensions in metres sorted ascending, ``mass_kg`` and the
    ``source`` of both."""

    name: str
    ycb_id: str
    extents_m: tuple[float, float, float]
    mass_kg: float
    source: str

    def __post_init__(self) -> None:
        ext = tuple(float(v) for v in self.extents_m)
        if len(ext) != 3 or any(v <= 0 for v in ext) or list(ext) != sorted(ext):
            raise ValueError(f"{self.name}: extents_m must be 3 positive sizes sorted ascending, got {self.extents_m}")
        if not self.mass_kg > 0:
            raise ValueError(f"{self.name}: mass_kg must be positive, got {self.mass_kg}")
        object.__setattr__(self, "extents_m", ext)


_MASS = "mass: Calli et al. 2015 p. 43 (via google-deepmind/dm_robotics ycb_object.py)"
_SCAN = "size: google_16k scan bbox (haosulab/ManiSkill info_pick_v0.json @55876d8)"


def _mm(*sides: float) -> tuple[float, float, float]:
    """Sorted sizes (m) from sizes in millimetres."""
    a, b, c = sorted(sides)
    return (a / 1000.0, b / 1000.0, c / 1000.0)


#: Table 4.3 object → its real counterpart.
REFERENCES: dict[str, YcbReference] = {
    # A boxed food the Panda hand (80 mm stroke) closes on: the pudding box's 41 mm side,
    # like the thesis's ~45 mm snack box; the cracker box (the other snack box in YCB) is
    # 72 mm thick in its scan, past trial.GRASPABLE_WIDTH (70 mm) and near the stroke.
    "snack_box": YcbReference("pudding box", "008_pudding_box", _mm(41.2, 92.3, 115.0), 0.187,
                              f"{_SCAN}; {_MASS}"),
    # YCB's only cube of hand size (the wood block is 94 x 94 x 210 mm, the foam brick a
    # 52 x 53 x 78 mm brick); sides 58.3-60.4 mm in the scan, mean 59.3 mm.
    "cube": YcbReference("Rubik's cube", "077_rubiks_cube", _mm(59.3, 59.3, 59.3), 0.094,
                         f"{_SCAN}, mean of the three sides; {_MASS}"),
    "spam": YcbReference("potted meat can (Spam)", "010_potted_meat_can", _mm(59.1, 83.6, 103.9), 0.370,
                         f"{_SCAN}; {_MASS}"),
    "pringles": YcbReference("chips can (Pringles)", "001_chips_can", _mm(75.0, 75.0, 250.0), 0.205,
                             f"size: Calli et al. 2015 object table, nominal 75 x 250 mm (no google_16k scan); {_MASS}"),
    "baseball": YcbReference("baseball", "055_baseball", _mm(73.8, 73.8, 73.8), 0.148,
                             f"{_SCAN}, mean of 73.5-74.0 mm; {_MASS}"),
    "tennis_ball": YcbReference("tennis ball", "056_tennis_ball", _mm(67.4, 67.4, 67.4), 0.058,
                                f"{_SCAN}, mean of 66.5-68.0 mm; {_MASS}"),
    "apple": YcbReference("apple", "013_apple", _mm(72.3, 75.9, 75.9), 0.068, f"{_SCAN}; {_MASS}"),
    # The class generator makes a round bottle (body, shoulder, neck); of YCB's bottles the
    # mustard bottle is the one of that outline the hand can close on (60 mm side; the bleach
    # bottle is 72 mm). It is an oval bottle, so the instances get an oval body.
    "bottle": YcbReference("mustard bottle", "006_mustard_bottle", _mm(60.3, 99.0, 195.5), 0.603,
                           f"{_SCAN}; {_MASS}"),
    "screwdriver": YcbReference("Phillips screwdriver", "043_phillips_screwdriver", _mm(35.6, 35.6, 217.9), 0.097,
                                f"{_SCAN}, handle 35.5/35.7 mm averaged; {_MASS}"),
    "hammer": YcbReference("hammer", "048_hammer", _mm(33.5, 128.7, 337.9), 0.665, f"{_SCAN}; {_MASS}"),
    "dumbbell": YcbReference("1 lb aerobic dumbbell (not in YCB)", "", _mm(60.0, 60.0, 180.0), 0.45359237,
                             "mass: 1 lb (avoirdupois pound, exact); size: unsourced, the project's earlier "
                             "Table 4.3 size"),
    "banana": YcbReference("banana", "011_banana", _mm(37.7, 70.4, 198.8), 0.066, f"{_SCAN}; {_MASS}"),
    "mug": YcbReference("mug", "025_mug", _mm(81.5, 94.9, 107.0), 0.118,
                        f"{_SCAN} (scan turned about its axis: box as stored); {_MASS}"),
    "padlock": YcbReference("padlock", "038_padlock", _mm(29.6, 55.6, 71.9), 0.304, f"{_SCAN}; {_MASS}"),
}
