"""docs/schema.md must describe every group, dataset and attribute the code writes."""

import re
from pathlib import Path

import h5py

from granflow.data import FIELD_SPECS
from granflow.schema import SCHEMA_VERSION, write_profiles

DOC = (Path(__file__).resolve().parents[2] / "docs" / "schema.md").read_text()


def generic(path: str, fields: set[str], models: set[str]) -> str:
    parts = path.split("/")
    if len(parts) >= 2 and parts[0] == "layers" and parts[1] in fields:
        parts[1] = "<field>"
    if len(parts) >= 2 and parts[0] == "fits" and parts[1] in models:
        parts[1] = "<model>"
    if len(parts) >= 4 and parts[2] == "curves":
        parts[3] = "<field>"
    return "/".join(parts)


def test_every_path_and_attribute_is_documented(tmp_path, profile_set):
    write_profiles(tmp_path / "p.h5", profile_set)
    undocumented = []
    with h5py.File(tmp_path / "p.h5", "r") as f:
        objects = {"/": f}
        f.visititems(lambda name, obj: objects.setdefault(name, obj))
        for name, obj in objects.items():
            path = generic(name, set(profile_set.fields), set(profile_set.fits))
            if path != "/" and f"`{path}`" not in DOC:
                undocumented.append(path)
            if isinstance(obj, h5py.Group) and not path.startswith(
                ("source", "layers/diagnostics")
            ):
                for attr in obj.attrs:
                    if f"`{attr}`" not in DOC:
                        undocumented.append(f"{path} attr {attr}")
    assert undocumented == []


def test_version_and_fields_documented():
    assert f"version {SCHEMA_VERSION}" in DOC
    table = set(re.findall(r"^\| `([a-z_A-Z]+)`", DOC, flags=re.M))
    for name in FIELD_SPECS:
        base = re.sub(r"_(xx|xy|yx|yy)$", "", name)
        assert name in table or base in DOC, name
