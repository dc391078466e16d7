"""ARKit channel names, face regions and control ids: the vocabulary shared by every module.

The canonical channel order is Apple's ARKit order, which is also the column order of most
Live Link Face exports. Everything in the package (arrays, the bundle, the Rust service) indexes
blendshape weights in this order.
"""

from __future__ import annotations

# The 52 ARKit blendshape names, camelCase, in canonical order.
CHANNELS: tuple[str, ...] = (
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft",
    "eyeSquintLeft", "eyeWideLeft",
    "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight", "eyeLookOutRight", "eyeLookUpRight",
    "eyeSquintRight", "eyeWideRight",
    "jawForward", "jawLeft", "jawRight", "jawOpen",
    "mouthClose", "mouthFunnel", "mouthPucker", "mouthLeft", "mouthRight",
    "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft", "mouthFrownRight",
    "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft", "mouthStretchRight",
    "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper",
    "mouthPressLeft", "mouthPressRight", "mouthLowerDownLeft", "mouthLowerDownRight",
    "mouthUpperUpLeft", "mouthUpperUpRight",
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight",
    "noseSneerLeft", "noseSneerRight",
    "tongueOut",
)
CHANNEL_INDEX: dict[str, int] = {name: i for i, name in enumerate(CHANNELS)}

# Head and eye rotations of a Live Link Face export, kept and passed through untouched.
ROTATIONS: tuple[str, ...] = (
    "HeadYaw", "HeadPitch", "HeadRoll",
    "LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll",
    "RightEyeYaw", "RightEyePitch", "RightEyeRoll",
)

# The twelve control curves (centimetres on the reference rig), in bundle order.
CONTROLS: tuple[str, ...] = (
    "lips_inner_vertical", "lips_inner_horizontal",
    "lip_corner_left", "lip_corner_right",
    "upper_lip_protrusion", "lower_lip_protrusion",
    "eyelid_left", "eyelid_right",
    "brow_inner_left", "brow_outer_left", "brow_inner_right", "brow_outer_right",
)

# Landmark pairs (68-point numbering) whose mean distance defines each control.
CONTROL_PAIRS: dict[str, tuple[tuple[int, int], ...]] = {
    "lips_inner_vertical": ((62, 66),),
    "lips_inner_horizontal": ((60, 64),),
    "lip_corner_left": ((51, 54),),
    "lip_corner_right": ((51, 48),),
    "upper_lip_protrusion": ((27, 51),),
    "lower_lip_protrusion": ((8, 57),),
    "eyelid_left": ((43, 47), (44, 46)),
    "eyelid_right": ((38, 40), (37, 41)),
    "brow_inner_left": ((22, 42),),
    "brow_outer_left": ((24, 45),),
    "brow_inner_right": ((21, 39),),
    "brow_outer_right": ((19, 36),),
}

EYE_LOOK: tuple[str, ...] = tuple(c for c in CHANNELS if c.startswith("eyeLook"))

# Channels no network ever changes (conditioning inputs at most).
PASS_THROUGH: tuple[str, ...] = EYE_LOOK + ("tongueOut",)


def _region_channels(prefixes: tuple[str, ...]) -> tuple[str, ...]:
    return tuple(c for c in CHANNELS if c.startswith(prefixes) and c not in PASS_THROUGH)


# Output channels of each region's networks.
REGION_OUTPUTS: dict[str, tuple[str, ...]] = {
    "lower_face": _region_channels(("jaw", "mouth", "cheek", "noseSneer")),
    "eyelids": _region_channels(("eyeBlink", "eyeSquint", "eyeWide")),
    "upper_face": _region_channels(("brow",)),
}

# Controls each region is driven by (conditioning channels are added by the model config).
REGION_CONTROLS: dict[str, tuple[str, ...]] = {
    "lower_face": CONTROLS[:6],
    "eyelids": ("eyelid_left", "eyelid_right"),
    "upper_face": CONTROLS[8:],
}


def mirror_name(name: str) -> str:
    """The left/right counterpart of a channel, control or rotation name (itself if unsided)."""
    for a, b in (("Left", "Right"), ("_left", "_right")):
        if a in name:
            return name.replace(a, b)
        if b in name:
            return name.replace(b, a)
    return name


def pascal_to_camel(name: str) -> str:
    """Live Link Face's `EyeBlinkLeft` -> ARKit's `eyeBlinkLeft`."""
    return name[:1].lower() + name[1:]


assert len(CHANNELS) == 52
assert sum(len(v) for v in REGION_OUTPUTS.values()) + len(PASS_THROUGH) == 52
