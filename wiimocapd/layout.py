"""Where the eight accelerometers sit on the body, and how each is mounted: the one sensor layout.

Everything that needs to know which sensor is which reads it here: the frame order and the
device kind of each sensor (capture, wire, config), the controller slot a sensor hangs off
(training's controller dropout), the limbs (the per-limb networks), the placement on the body
(synthesis). Frame position ``2i`` is slot ``i``'s Wii Remote, ``2i + 1`` its Nunchuk
(:func:`slot_layout`).

A :class:`SensorSpec` puts one device on one bone (from ``joint`` towards ``child``) at a fraction
along it, turned by a mounting rotation. Device axes (Wii Remote and Nunchuk alike, as used by this
project): +Y along the device's long axis (the Wii Remote's IR end, the Nunchuk's cable end
reversed), +Z out of the button face, +X = Y x Z (right-handed). Strapped on, +Y points along the
bone towards the child joint and +Z faces away from the body ("face" direction).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Final

from . import errors

if TYPE_CHECKING:  # numpy only where arrays are made: the wire format reads this module too
    import numpy as np
    from numpy.typing import NDArray


@dataclass(frozen=True)
class SensorSpec:
    """One accelerometer on the body.

    Attributes
    ----------
    name : str
        Sensor name in frames and on the wire (``forearm_l`` ...).
    kind : {"remote", "nunchuk"}
        Which device: sets its range and which half of a controller slot it is.
    slot : int
        Controller slot 0..3 (the Nunchuk hangs off the same slot's Wii Remote).
    joint, child : str
        Bone the sensor is strapped to, in the joint set's names (``LowerArm_L`` -> ``Hand_L``).
    fraction : float
        Position along the bone from ``joint`` (0) to ``child`` (1).
    face : tuple of 3 floats
        Direction the button face points, in the segment's canonical frame (the T-pose,
        ``skeleton.canonical``); only its part perpendicular to the bone counts.
    standoff_m : float
        Distance of the sensor from the bone axis along ``face`` (limb radius).
    """

    name: str
    kind: str
    slot: int
    joint: str
    child: str
    fraction: float = 0.6
    face: tuple[float, float, float] = (0.0, 1.0, 0.0)
    standoff_m: float = 0.04


@dataclass(frozen=True)
class SensorLayout:
    """The ordered sensors of a frame; frame column ``3*i:3*i+3`` is sensor ``i``."""

    name: str
    sensors: tuple[SensorSpec, ...] = field(default_factory=tuple)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.sensors)

    @property
    def kinds(self) -> tuple[str, ...]:
        """The device of each sensor, ``"remote"`` or ``"nunchuk"``, in frame order."""
        return tuple(s.kind for s in self.sensors)

    def __len__(self) -> int:
        return len(self.sensors)

    def kinds_of(self, names: Sequence[str]) -> tuple[str, ...]:
        """The device of each named sensor (ConfigError for a name the layout lacks)."""
        return tuple(self.sensors[self.index(n)].kind for n in names)

    def index(self, name: str) -> int:
        """Frame position of a sensor by name."""
        try:
            return self.names.index(name)
        except ValueError:
            raise errors.ConfigError(f"unknown sensor {name!r}; known: {', '.join(self.names)}"
                                     ) from None

    def subset(self, names: list[str] | tuple[str, ...]) -> SensorLayout:
        """The same layout restricted to ``names`` (kept in layout order)."""
        wanted = set(names)
        for n in wanted:
            self.index(n)
        return SensorLayout(self.name, tuple(s for s in self.sensors if s.name in wanted))

    def slots(self) -> list[int]:
        """Controller slots the layout uses, in order."""
        return sorted({s.slot for s in self.sensors})

    def slot_sensors(self, slot: int) -> tuple[int | None, int | None]:
        """Frame positions of the Wii Remote and the Nunchuk of a slot (None if not worn)."""
        remote = next((i for i, s in enumerate(self.sensors)
                       if s.slot == slot and s.kind == "remote"), None)
        nunchuk = next((i for i, s in enumerate(self.sensors)
                        if s.slot == slot and s.kind == "nunchuk"), None)
        return remote, nunchuk

    def feature_columns(self, names: tuple[str, ...] | None = None) -> NDArray[np.int64]:
        """Column indices into a 3-per-sensor feature vector for ``names`` (default: all)."""
        import numpy as np

        idx = [self.index(n) for n in (names or self.names)]
        return np.array([3 * i + k for i in idx for k in range(3)], dtype=np.int64)

    def to_json(self) -> dict[str, object]:
        return {"name": self.name, "sensors": [asdict(s) for s in self.sensors]}

    @classmethod
    def from_json(cls, data: dict[str, object]) -> SensorLayout:
        try:
            raw = data["sensors"]
            if not isinstance(raw, list):
                raise TypeError("'sensors' is not a list")
            sensors = tuple(SensorSpec(**{**s, "face": tuple(s["face"])}) for s in raw)
            return cls(str(data["name"]), sensors)
        except (KeyError, TypeError) as err:
            raise errors.ModelError(f"bad sensor layout: {err}") from err

    def dumps(self) -> str:
        return json.dumps(self.to_json(), sort_keys=True)


def _limb(side: str, slot: int, upper: str, lower: str, end: str, remote_name: str,
          nunchuk_name: str, face: tuple[float, float, float]) -> tuple[SensorSpec, SensorSpec]:
    suffix = side.upper()
    return (
        SensorSpec(remote_name, "remote", slot, f"{lower}_{suffix}", f"{end}_{suffix}",
                   fraction=0.6, face=face),
        SensorSpec(nunchuk_name, "nunchuk", slot, f"{upper}_{suffix}", f"{lower}_{suffix}",
                   fraction=0.5, face=face),
    )


SLOT_KINDS: Final = ("remote", "nunchuk")
"""A controller slot's two sensors in frame order: its Wii Remote, then its Nunchuk."""


@dataclass(frozen=True)
class Limb:
    """One limb's two sensors (Wii Remote, Nunchuk) and the joints they explain."""

    sensors: tuple[str, str]
    joints: tuple[str, ...]


#: The paper's layout (figure 2): a Wii Remote on each forearm and shin, its Nunchuk on the cable
#: on the upper arm or thigh. ``face`` is in each segment's canonical frame (``skeleton.canonical``:
#: the T-pose, palms down): on the arms +Y, up in the T-pose, which is the lateral side of a
#: hanging arm (the back of the forearm with the palm turned to the thigh); on the legs +Z, the
#: front of the thigh and shin. (In the shipped mocap skeleton's own bone frames that is local
#: +Y on the left arm and -Y on the right, +Z / -Z on the legs: the placement the bundled model
#: was trained with.)
DEFAULT_LAYOUT = SensorLayout("xie2008-8", (
    *_limb("l", 0, "UpperArm", "LowerArm", "Hand", "forearm_l", "upperarm_l", (0.0, 1.0, 0.0)),
    *_limb("r", 1, "UpperArm", "LowerArm", "Hand", "forearm_r", "upperarm_r", (0.0, 1.0, 0.0)),
    *_limb("l", 2, "UpperLeg", "LowerLeg", "Foot", "shin_l", "thigh_l", (0.0, 0.0, 1.0)),
    *_limb("r", 3, "UpperLeg", "LowerLeg", "Foot", "shin_r", "thigh_r", (0.0, 0.0, 1.0)),
))


#: The limbs of :data:`DEFAULT_LAYOUT`, one per controller slot: an arm's sensors explain its
#: shoulder, upper arm, forearm and hand; a leg's its thigh, shin and foot (the hips are shared).
DEFAULT_LIMBS: Final = tuple(
    Limb((DEFAULT_LAYOUT.sensors[r].name, DEFAULT_LAYOUT.sensors[n].name), joints)
    for (r, n), joints in (
        (DEFAULT_LAYOUT.slot_sensors(0), ("Shoulder_L", "UpperArm_L", "LowerArm_L", "Hand_L")),
        (DEFAULT_LAYOUT.slot_sensors(1), ("Shoulder_R", "UpperArm_R", "LowerArm_R", "Hand_R")),
        (DEFAULT_LAYOUT.slot_sensors(2), ("UpperLeg_L", "LowerLeg_L", "Foot_L")),
        (DEFAULT_LAYOUT.slot_sensors(3), ("UpperLeg_R", "LowerLeg_R", "Foot_R")),
    )
    if r is not None and n is not None
)


def slot_layout(names: Sequence[str], base: SensorLayout = DEFAULT_LAYOUT) -> SensorLayout:
    """The layout of a frame in controller-slot order: ``names[2i]`` is slot ``i``'s Wii
    Remote, ``names[2i + 1]`` its Nunchuk, each placed where ``base`` puts that segment.

    The device kind comes from the slot position, not from the segment: a Wii Remote strapped
    to a thigh is still a Wii Remote (its range, its spike threshold).
    """
    out = []
    for i, name in enumerate(names):
        spec = base.sensors[base.index(name)]
        out.append(SensorSpec(**{**asdict(spec), "kind": SLOT_KINDS[i % 2], "slot": i // 2}))
    return SensorLayout(base.name, tuple(out))
