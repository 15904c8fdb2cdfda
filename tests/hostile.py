"""Hostile files for the tests: pickles whose only effect, if anything ever unpickled them, is to write a
marker file in a temporary folder. A test passes only if the marker never appears."""

from __future__ import annotations

import base64
import io
import json
import pickle
import zipfile
from pathlib import Path

import torch


class Payload:
    """Unpickling this calls `exec`, which writes `marker`."""

    def __init__(self, marker: Path):
        self.marker = Path(marker)

    def __reduce__(self):
        return (exec, (f"open({str(self.marker)!r}, 'w').write('code ran')",))


def pickle_payload(marker: Path, protocol: int = 2) -> bytes:
    return pickle.dumps({"mean": Payload(marker), "var": Payload(marker)}, protocol=protocol)


def torch_payload(path: Path, marker: Path, wrap=lambda payload: {"state": payload}) -> Path:
    """A torch file (torch.save's zip format) holding a payload, e.g. posing as a checkpoint."""
    buffer = io.BytesIO()
    torch.save(wrap(Payload(marker)), buffer)
    path.write_bytes(buffer.getvalue())
    return path


def sb3_zip_with_payload(path: Path, marker: Path, policy_state: dict | None = None) -> Path:
    """An SB3-style model.zip whose `data` entry holds a serialized `lr_schedule` (cloudpickle's format)."""
    data = {"lr_schedule": {":type:": "<class 'function'>",
                            ":serialized:": base64.b64encode(pickle.dumps(Payload(marker))).decode()}}
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("data", json.dumps(data))
        buffer = io.BytesIO()
        torch.save(policy_state or {}, buffer)
        archive.writestr("policy.pth", buffer.getvalue())
    return path


def billion_laughs(levels: int = 9) -> str:
    """A small YAML document whose nested aliases expand to 9^levels strings."""
    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    names = "abcdefghijklmnop"
    for level in range(1, levels):
        lines.append(f"{names[level]}: &{names[level]} [" + ",".join([f"*{names[level - 1]}"] * 9) + "]")
    return "\n".join(lines) + "\n"
