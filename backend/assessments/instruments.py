"""FMA-UE (motor, 0-66) and ARAT (0-57): item lists, allowed values and scoring.

Item keys are ``SECTION.SUBSECTION.name`` for FMA-UE (Fugl-Meyer et al. 1975,
Gothenburg protocol) and ``subtest.name`` for ARAT (Lyle 1981); see
``docs/CLINICAL.md``. Totals and subtotals are computed here, never taken from the
client.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

Instrument = Literal["fmaue", "arat"]


@dataclass(frozen=True)
class Item:
    key: str
    label: str
    allowed: tuple[int, ...]
    group: str  # subtotal it counts towards


@dataclass(frozen=True)
class Catalog:
    instrument: Instrument
    title: str
    max_total: int
    mcid: float
    groups: dict[str, str]  # group key -> label
    items: tuple[Item, ...] = field(default=())


def _fma(
    section: str, sub: str, name: str, label: str, allowed: tuple[int, ...] = (0, 1, 2)
) -> Item:
    return Item(f"{section}.{sub}.{name}" if sub else f"{section}.{name}", label, allowed, section)


_REFLEX = (0, 2)
FMAUE = Catalog(
    instrument="fmaue",
    title="Fugl-Meyer Assessment, upper extremity, motor",
    max_total=66,
    mcid=10.0,
    groups={
        "A": "A. Shoulder / elbow / forearm",
        "B": "B. Wrist",
        "C": "C. Hand",
        "D": "D. Coordination / speed",
    },
    items=(
        _fma("A", "I", "flexors", "Reflex activity: flexors (biceps, finger flexors)", _REFLEX),
        _fma("A", "I", "extensors", "Reflex activity: extensors (triceps)", _REFLEX),
        _fma("A", "II", "shoulder_retraction", "Flexor synergy: shoulder retraction"),
        _fma("A", "II", "shoulder_elevation", "Flexor synergy: shoulder elevation"),
        _fma("A", "II", "shoulder_abduction", "Flexor synergy: shoulder abduction (90 deg)"),
        _fma("A", "II", "shoulder_external_rotation", "Flexor synergy: shoulder external rotation"),
        _fma("A", "II", "elbow_flexion", "Flexor synergy: elbow flexion"),
        _fma("A", "II", "forearm_supination", "Flexor synergy: forearm supination"),
        _fma(
            "A",
            "II",
            "shoulder_adduction_internal_rotation",
            "Extensor synergy: shoulder adduction / internal rotation",
        ),
        _fma("A", "II", "elbow_extension", "Extensor synergy: elbow extension"),
        _fma("A", "II", "forearm_pronation", "Extensor synergy: forearm pronation"),
        _fma("A", "III", "hand_to_lumbar_spine", "Mixing synergies: hand to lumbar spine"),
        _fma("A", "III", "shoulder_flexion_0_90", "Mixing synergies: shoulder flexion 0-90 deg"),
        _fma(
            "A",
            "III",
            "pronation_supination_elbow_90",
            "Mixing synergies: pronation-supination, elbow at 90 deg",
        ),
        _fma("A", "IV", "shoulder_abduction_0_90", "Little or no synergy: shoulder abduction 0-90"),
        _fma("A", "IV", "shoulder_flexion_90_180", "Little or no synergy: shoulder flexion 90-180"),
        _fma(
            "A",
            "IV",
            "pronation_supination_elbow_0",
            "Little or no synergy: pronation-supination, elbow at 0 deg",
        ),
        _fma("A", "V", "normal_reflex_activity", "Normal reflex activity (only when A.IV is full)"),
        _fma("B", "", "stability_elbow_90", "Wrist stability at 15 deg dorsiflexion, elbow 90"),
        _fma("B", "", "flexion_extension_elbow_90", "Repeated wrist flexion/extension, elbow 90"),
        _fma("B", "", "stability_elbow_0", "Wrist stability at 15 deg dorsiflexion, elbow 0"),
        _fma("B", "", "flexion_extension_elbow_0", "Repeated wrist flexion/extension, elbow 0"),
        _fma("B", "", "circumduction", "Wrist circumduction"),
        _fma("C", "", "mass_flexion", "Finger mass flexion"),
        _fma("C", "", "mass_extension", "Finger mass extension"),
        _fma("C", "", "grasp_a_hook", "Grasp a: hook grasp"),
        _fma("C", "", "grasp_b_thumb_adduction", "Grasp b: thumb adduction"),
        _fma("C", "", "grasp_c_pincer", "Grasp c: pincer grasp"),
        _fma("C", "", "grasp_d_cylinder", "Grasp d: cylinder grasp"),
        _fma("C", "", "grasp_e_spherical", "Grasp e: spherical grasp"),
        _fma("D", "", "tremor", "Finger to nose: tremor"),
        _fma("D", "", "dysmetria", "Finger to nose: dysmetria"),
        _fma("D", "", "time", "Finger to nose: time"),
    ),
)

_ARAT_0_3 = (0, 1, 2, 3)


def _arat(group: str, name: str, label: str) -> Item:
    return Item(f"{group}.{name}", label, _ARAT_0_3, group)


#: Within each subtest the first item is the hardest and the second the easiest (Lyle).
ARAT = Catalog(
    instrument="arat",
    title="Action Research Arm Test",
    max_total=57,
    mcid=5.7,
    groups={"grasp": "Grasp", "grip": "Grip", "pinch": "Pinch", "gross": "Gross movement"},
    items=(
        _arat("grasp", "block_10cm", "Block, wood, 10 cm cube"),
        _arat("grasp", "block_2_5cm", "Block, wood, 2.5 cm cube"),
        _arat("grasp", "block_5cm", "Block, wood, 5 cm cube"),
        _arat("grasp", "block_7_5cm", "Block, wood, 7.5 cm cube"),
        _arat("grasp", "ball_7_5cm", "Ball (cricket), 7.5 cm diameter"),
        _arat("grasp", "stone", "Sharpening stone, 10 x 2.5 x 1 cm"),
        _arat("grip", "pour_water", "Pour water from glass to glass"),
        _arat("grip", "tube_2_25cm", "Tube 2.25 cm"),
        _arat("grip", "tube_1cm", "Tube 1 x 16 cm"),
        _arat("grip", "washer_over_bolt", "Washer (3.5 cm) over bolt"),
        _arat("pinch", "ball_bearing_ring_finger", "Ball bearing 6 mm, ring finger and thumb"),
        _arat("pinch", "marble_index", "Marble 1.5 cm, index finger and thumb"),
        _arat("pinch", "ball_bearing_middle", "Ball bearing, middle finger and thumb"),
        _arat("pinch", "ball_bearing_index", "Ball bearing, index finger and thumb"),
        _arat("pinch", "marble_ring_finger", "Marble, ring finger and thumb"),
        _arat("pinch", "marble_middle", "Marble, middle finger and thumb"),
        _arat("gross", "hand_behind_head", "Place hand behind head"),
        _arat("gross", "hand_on_head", "Place hand on top of head"),
        _arat("gross", "hand_to_mouth", "Hand to mouth"),
    ),
)

CATALOGS: dict[str, Catalog] = {"fmaue": FMAUE, "arat": ARAT}
FMA_A_IV = tuple(i.key for i in FMAUE.items if i.key.startswith("A.IV."))
FMA_A_V = "A.V.normal_reflex_activity"


@dataclass(frozen=True)
class ItemError:
    item: str
    msg: str


@dataclass(frozen=True)
class Scored:
    items: dict[str, int]
    subtotals: dict[str, int]
    total: int
    implied: list[str]  # items filled in by the ARAT shortcut or the A.V rule


def _check_value(item: Item, value: object) -> ItemError | None:
    if type(value) is not int or value not in item.allowed:
        allowed = ", ".join(str(a) for a in item.allowed)
        return ItemError(item.key, f"{item.key}: allowed values are {allowed}; got {value!r}")
    return None


def score(instrument: str, raw: dict[str, int | None]) -> Scored | list[ItemError]:
    """Validate every item and compute subtotals and the total, or list what is wrong."""
    catalog = CATALOGS[instrument]
    known = {i.key: i for i in catalog.items}
    errors = [ItemError(k, f"{k}: not an item of {instrument}") for k in raw if k not in known]
    items: dict[str, int] = {}
    implied: list[str] = []
    given = {k: v for k, v in raw.items() if k in known and v is not None}
    if instrument == "arat":
        for group in catalog.groups:
            keys = [i.key for i in catalog.items if i.group == group]
            hardest, easiest, rest = keys[0], keys[1], keys[2:]
            fill: int | None = None
            if given.get(hardest) == 3:
                fill = 3
            elif given.get(easiest) == 0:
                fill = 0
            if fill is not None:
                for k in ([easiest] if fill == 3 else []) + rest:
                    if k not in given:
                        given[k] = fill
                        implied.append(k)
    else:
        a_iv = [given.get(k) for k in FMA_A_IV]
        if all(isinstance(v, int) for v in a_iv) and sum(v for v in a_iv if v) < 6:
            v = given.get(FMA_A_V)
            if v not in (None, 0):
                errors.append(
                    ItemError(
                        FMA_A_V,
                        f"{FMA_A_V}: scored only when A.IV is full (6); A.IV is "
                        f"{sum(v for v in a_iv if v)}, so the allowed value is 0",
                    )
                )
            elif v is None:
                given[FMA_A_V] = 0
                implied.append(FMA_A_V)
    for item in catalog.items:
        if item.key not in given:
            errors.append(
                ItemError(
                    item.key,
                    f"{item.key}: required; allowed values are "
                    + ", ".join(str(a) for a in item.allowed),
                )
            )
            continue
        err = _check_value(item, given[item.key])
        if err is not None:
            errors.append(err)
        else:
            items[item.key] = int(given[item.key])  # type: ignore[arg-type]
    if errors:
        return errors
    subtotals = {
        g: sum(items[i.key] for i in catalog.items if i.group == g) for g in catalog.groups
    }
    return Scored(items=items, subtotals=subtotals, total=sum(subtotals.values()), implied=implied)
