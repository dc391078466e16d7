#!/usr/bin/env python3
"""Writes the seed corpora of the fuzz targets (corpus/<target>/seed-*), generated from scratch:
small valid and near-valid inputs of each decoder. Never copies of recorded takes."""
import json
import math
import os
import struct

HERE = os.path.dirname(os.path.abspath(__file__))
NAMES = ["JawOpen", "EyeBlinkLeft", "EyeBlinkRight", "MouthSmileLeft", "MouthClose"]
ROTS = ["HeadYaw", "HeadPitch", "HeadRoll"]


def write(target, name, data):
    d = os.path.join(HERE, "corpus", target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, "seed-" + name), "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())


def csv(frames=8, sep=",", names=NAMES + ROTS, fps=60, start="00:00:00:00"):
    h, m, s, ff = (int(x) for x in start.split(":"))
    rows = [sep.join(["Timecode", "BlendShapeCount"] + names)]
    for t in range(frames):
        f = ff + t
        tc = "%02d:%02d:%02d:%02d.%03d" % (h, m, s + f // fps, f % fps, (t * 37) % 1000)
        vals = ["%.4f" % (0.3 + 0.2 * math.sin(0.3 * t + c)) for c in range(len(names))]
        rows.append(sep.join([tc, str(len(names))] + vals))
    return "\n".join(rows) + "\n"


def csv_seeds():
    write("livelink_csv", "basic", csv())
    write("livelink_csv", "30fps", csv(fps=30))
    write("livelink_csv", "midnight", csv(start="23:59:59:55"))
    write("livelink_csv", "semicolon", csv(sep=";"))
    write("livelink_csv", "lost-frame", csv().replace("\n00:00:00:03", "\n00:00:00:03.000,0\n00:00:00:03", 1))
    write("livelink_csv", "no-timecode", "JawOpen,EyeBlinkLeft\n0.1,0.2\n0.3,0.4\n")
    write("livelink_csv", "ragged", csv().rsplit(",", 1)[0] + "\n")
    write("livelink_csv", "nan", csv().replace("0.3", "NaN", 1))
    write("livelink_csv", "header-only", csv(frames=0))
    write("livelink_csv", "quoted", '"Timecode","JawOpen"\n"00:00:00:01.000","0.5"\n"00:00:00:02.000","0.6"\n')


def anim(frames=6, names=("jawOpen", "eyeBlinkLeft", "headYaw"), fps=60.0, timecodes=False):
    a = {"fps": fps, "names": list(names),
         "frames": [[round(0.3 + 0.1 * math.sin(t + c), 4) for c in range(len(names))] for t in range(frames)]}
    if timecodes:
        a["timecodes"] = ["00:00:00:%02d.000" % t for t in range(frames)]
    return a


def ops():
    r = {"start": 1, "end": 4}
    return [
        dict(op="set", control="lips_inner_vertical", value=0.5, ramp=1, **r),
        dict(op="set", control="lips_inner_vertical", values=[0.1, 0.2, 0.3], **r),
        dict(op="offset", control="lips_inner_vertical", amount=0.2, **r),
        dict(op="scale", control="lips_inner_vertical", factor=1.5, **r),
        dict(op="smooth", control="lips_inner_vertical", radius=2, **r),
        dict(op="close_mouth", ramp=2, **r),
        dict(op="open_mouth", value=1.0, **r),
        dict(op="insert_blink", **r),
        dict(op="smile", amount=0.3, **r),
        dict(op="raise_brows", amount=0.2, **r),
    ]


def json_seeds():
    write("json_bodies", "animation", json.dumps(anim()))
    write("json_bodies", "animation-timecodes", json.dumps(anim(timecodes=True)))
    write("json_bodies", "curves", json.dumps({"fps": 30, "names": ["lips_inner_vertical"], "frames": [[0.1], [0.2]]}))
    write("json_bodies", "clean-query", json.dumps({"strength": 0.5}))
    write("json_bodies", "edit", json.dumps({"animation": anim(), "edits": ops(), "mode": "regenerate",
                                              "locks": [{"channels": ["jawOpen"], "start": 0, "end": 2}]}))
    write("json_bodies", "edit-csv", json.dumps({"animation_csv": csv(4), "edits": ops()[:2]}))
    write("json_bodies", "deep", "[" * 200 + "]" * 200)
    write("json_bodies", "huge-numbers", '{"fps":1e400,"names":["a"],"frames":[[1e39]]}')


def ws_seeds():
    write("ws_message", "open", json.dumps({"type": "open", "animation": anim(),
                                            "options": {"mode": "preserve", "binary": True, "window_frames": 16}}))
    write("ws_message", "open-csv", json.dumps({"type": "open", "animation_csv": csv(4)}))
    write("ws_message", "edit", json.dumps({"type": "edit", "seq": 7, "ops": ops(), "locks": [{"channels": []}]}))
    write("ws_message", "export", json.dumps({"type": "export", "seq": 9, "format": "csv"}))
    weights = [0.25, -1.0, 3.5, 0.0, 1e-3, 2.0]
    write("ws_message", "binary", struct.pack("<QIII", 3, 10, 12, 3) + struct.pack("<6f", *weights))
    write("ws_message", "binary-empty", struct.pack("<QIII", 1, 5, 5, 61))
    write("ws_message", "binary-bad-len", struct.pack("<QIII", 1, 0, 2, 2) + b"\0" * 12)


if __name__ == "__main__":
    csv_seeds()
    json_seeds()
    ws_seeds()
