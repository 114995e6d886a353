"""The common profile schema (v1) in HDF5, and the CSV exchange format.

Layout, relative to a *profile root* (``/`` of a profile file, ``/profiles`` of a run file)::

    <root>                     attrs schema="granflow.profiles", schema_version="1.<minor>"
    <root>/layers              attrs layer_width, layer_width_units, origin, t_start, t_end,
                               time_units, n_frames
    <root>/layers/y            dimension scale: layer centres (units, long_name)
    <root>/layers/<field>/     attrs units, long_name
        mean, stderr, count    (L,) each, attached to y; units and long_name on each
    <root>/layers/diagnostics  attrs: extra scalars (steadiness checks, ...), JSON-encoded
    <root>/covariance          attrs fields (JSON list), n_blocks, block_length (since 1.2)
        matrix                 (K L, K L) joint covariance of the fields' layer means
    <root>/scene/{sin_theta,g,diameter,mass}   scalar datasets with units and long_name
    <root>/source              attrs: where the profiles came from (JSON-encoded values)
    <root>/fits/<model>        attrs model, chi2, dof, chi2_dof, warnings, info (JSON)
        parameter_names, value, stderr         (P,) every reported parameter
        free, covariance                       (F,), (F, F) the fitted ones
        curves/<field>                         (L,) the model on the layer grid
    <root>/constitutive        attrs alpha0, beta, alpha_over_beta (+ _stderr), h, notes (1.3)
        <coefficient>/         mean, stderr, resolved (L,) for mu, mu_r, mu_B, alpha, beta
        kinetic/<coefficient>  (L,) the paper's eq. (mumu) estimates of mu, mu_r, mu_B
    <root>/provenance          attrs: versions, command line, resolved config, seed, time

``docs/schema.md`` documents this; ``tests/core/test_schema_doc.py`` checks the two agree.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import re
import shutil
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from granflow.atomic import atomic_output
from granflow.data import (
    CSV_FIELDS,
    FIELD_SPECS,
    Field,
    FitResult,
    ProfileCovariance,
    ProfileSet,
    SceneMeta,
)
from granflow.errors import InputFileError, InputWarning, SchemaVersionError

SCHEMA_NAME = "granflow.profiles"
#: 1.1: the sweep container (docs/sweep.md); 1.2: /covariance; 1.3: the stress fields
SCHEMA_VERSION = "1.3"
SUPPORTED_MAJOR = 1
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"

#: scene metadata: name -> (units, long_name)
SCENE_SPECS: dict[str, tuple[str, str]] = {
    "sin_theta": ("1", "sine of the inclination angle"),
    "g": ("sigma/tau^2", "gravitational acceleration"),
    "diameter": ("sigma", "particle diameter"),
    "mass": ("m", "particle mass"),
}
Y_SPEC = ("sigma", "layer centre, distance from the profile origin normal to the slope")
COUNT_SPEC = ("1", "effective number of independent samples")

#: CSV comment keys: name -> type
CSV_META: dict[str, type] = {
    "sin_theta": float,
    "g": float,
    "diameter": float,
    "mass": float,
    "layer_width": float,
    "cg_width": float,
    "t_start": float,
    "t_end": float,
    "n_frames": int,
    "origin": str,
}


# ----------------------------------------------------------------------------- HDF5 writing
def _h5py():
    import h5py

    return h5py


def _str_attr(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value, default=_json_default)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _dataset(group, name: str, data, units: str, long_name: str):
    ds = group.create_dataset(name, data=data)
    ds.attrs["units"] = units
    ds.attrs["long_name"] = long_name
    return ds


def write_provenance(group, provenance: dict[str, Any]) -> None:
    """Write ``provenance`` as attributes of ``group`` (non-strings JSON-encoded)."""
    for key, value in provenance.items():
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            group.attrs[key] = value
        else:
            group.attrs[key] = _str_attr(value)


def _write_fit(fits_group, fit: FitResult, y_scale) -> None:
    if fit.model in fits_group:
        del fits_group[fit.model]
    g = fits_group.create_group(fit.model)
    g.attrs["model"] = fit.model
    g.attrs["chi2"] = float(fit.chi2)
    g.attrs["dof"] = int(fit.dof)
    g.attrs["chi2_dof"] = float(fit.chi2_dof)
    g.attrs["warnings"] = json.dumps(list(fit.warnings))
    g.attrs["info"] = json.dumps(fit.info, default=_json_default)
    names = list(fit.parameters)
    g.create_dataset(
        "parameter_names", data=np.array(names, dtype=object), dtype=_h5py().string_dtype()
    )
    _dataset(
        g,
        "value",
        np.array([fit.parameters[n][0] for n in names], float),
        "various",
        "parameter values, units per docs/models.md",
    )
    _dataset(
        g,
        "stderr",
        np.array([fit.parameters[n][1] for n in names], float),
        "various",
        "standard errors of the parameters",
    )
    g.create_dataset(
        "free", data=np.array(list(fit.free), dtype=object), dtype=_h5py().string_dtype()
    )
    _dataset(
        g,
        "covariance",
        np.asarray(fit.covariance, float).reshape(len(fit.free), len(fit.free)),
        "various",
        "covariance of the free parameters, in 'free' order",
    )
    curves = g.create_group("curves")
    for name, values in fit.curves.items():
        units, long_name = FIELD_SPECS.get(name, ("", name))
        ds = _dataset(curves, name, np.asarray(values, float), units, f"model: {long_name}")
        if y_scale is not None and ds.shape == y_scale.shape:
            ds.dims[0].attach_scale(y_scale)


def write_profile_root(root, profiles: ProfileSet) -> None:
    """Write ``profiles`` into the (empty) h5py group ``root``."""
    from granflow import __version__

    root.attrs["schema"] = SCHEMA_NAME
    root.attrs["schema_version"] = SCHEMA_VERSION
    root.attrs["granflow_version"] = __version__

    layers = root.create_group("layers")
    layers.attrs["layer_width"] = float(profiles.layer_width)
    layers.attrs["layer_width_units"] = "sigma"
    layers.attrs["origin"] = profiles.origin
    layers.attrs["t_start"] = float(profiles.t_start)
    layers.attrs["t_end"] = float(profiles.t_end)
    layers.attrs["time_units"] = "tau"
    layers.attrs["n_frames"] = int(profiles.n_frames)
    y = _dataset(layers, "y", np.asarray(profiles.y, float), *Y_SPEC)
    y.make_scale("y")
    n_layers = y.shape[0]
    for name, f in profiles.fields.items():
        if name in ("y", "diagnostics") or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
            raise ValueError(f"invalid profile field name {name!r}")
        g = layers.create_group(name)
        g.attrs["units"] = f.units
        g.attrs["long_name"] = f.long_name
        for part, data, (units, long_name) in (
            ("mean", f.mean, (f.units, f.long_name)),
            ("stderr", f.stderr, (f.units, f"standard error of the {f.long_name}")),
            ("count", f.count, COUNT_SPEC),
        ):
            arr = np.asarray(data, float)
            if arr.shape != (n_layers,):
                raise ValueError(
                    f"field {name}.{part} has shape {arr.shape}, expected ({n_layers},)"
                )
            ds = _dataset(g, part, arr, units, long_name)
            ds.dims[0].attach_scale(y)
    diag = layers.create_group("diagnostics")
    for key, value in profiles.attrs.items():
        diag.attrs[key] = json.dumps(value, default=_json_default)
    if profiles.covariance is not None:
        _write_covariance(root, profiles.covariance, n_layers)

    scene = root.create_group("scene")
    for name, (units, long_name) in SCENE_SPECS.items():
        _dataset(scene, name, float(getattr(profiles.scene, name)), units, long_name)

    source = root.create_group("source")
    for key, value in profiles.source.items():
        source.attrs[key] = _str_attr(value)

    fits = root.create_group("fits")
    for fit in profiles.fits.values():
        _write_fit(fits, fit, y)

    prov = root.create_group("provenance")
    write_provenance(prov, profiles.provenance)


def _write_covariance(root, cov: ProfileCovariance, n_layers: int) -> None:
    size = len(cov.fields) * n_layers
    if cov.matrix.shape != (size, size):
        raise ValueError(f"covariance has shape {cov.matrix.shape}, expected ({size}, {size})")
    g = root.create_group("covariance")
    g.attrs["fields"] = json.dumps(list(cov.fields))
    g.attrs["n_blocks"] = int(cov.n_blocks)
    g.attrs["block_length"] = int(cov.block_length)
    _dataset(
        g,
        "matrix",
        np.asarray(cov.matrix, float),
        "various",
        "covariance of the layer means, field-major (row i*L + k: field i, layer k)",
    )


def _read_covariance(root) -> ProfileCovariance | None:
    g = root.get("covariance")
    if g is None:
        return None
    return ProfileCovariance(
        fields=tuple(_attr_json(g.attrs["fields"])),
        matrix=g["matrix"][()],
        n_blocks=int(g.attrs["n_blocks"]),
        block_length=int(g.attrs["block_length"]),
    )


def write_profiles(target, profiles: ProfileSet) -> None:
    """Write a profile set to a new file ``target`` (atomically) or into an h5py group."""
    h5py = _h5py()
    if isinstance(target, h5py.Group):
        write_profile_root(target, profiles)
        return
    with atomic_output(target) as tmp, h5py.File(tmp, "w") as f:
        write_profile_root(f, profiles)


# ----------------------------------------------------------------------------- HDF5 reading
def is_hdf5(path: str | Path) -> bool:
    try:
        with open(path, "rb") as fh:
            return fh.read(8) == HDF5_SIGNATURE
    except OSError:
        return False


def check_version(version: Any, path: str | Path) -> None:
    """Refuse an unknown major version (minor versions only add)."""
    text = version.decode() if isinstance(version, bytes) else str(version)
    m = re.fullmatch(r"(\d+)\.(\d+)", text)
    if not m:
        raise SchemaVersionError(path, f"malformed schema_version {text!r}, expected 'MAJOR.MINOR'")
    if int(m.group(1)) != SUPPORTED_MAJOR:
        raise SchemaVersionError(
            path,
            f"profile schema version {text} is not supported: this granflow reads "
            f"{SUPPORTED_MAJOR}.x (upgrade granflow to read newer files)",
        )


def find_profile_root(f, path: str | Path):
    """The group holding a profile set: the file root, or ``/profiles`` of a run file."""
    for candidate in (f, f.get("profiles")):
        if candidate is not None and candidate.attrs.get("schema") == SCHEMA_NAME:
            check_version(candidate.attrs.get("schema_version", ""), path)
            return candidate
    raise InputFileError(
        path,
        "no granflow profile set in this HDF5 file (expected attribute "
        f"schema={SCHEMA_NAME!r} on / or /profiles); make one with 'granflow profile'",
    )


def _attr_json(value: Any) -> Any:
    if isinstance(value, bytes):
        value = value.decode()
    if isinstance(value, str):
        try:
            return json.loads(value)
        except json.JSONDecodeError:
            return value
    if isinstance(value, np.generic):
        return value.item()
    return value


def _read_strings(ds) -> list[str]:
    return [s.decode() if isinstance(s, bytes) else str(s) for s in ds[()]]


def _read_fit(g) -> FitResult:
    names = _read_strings(g["parameter_names"])
    values, errs = g["value"][()], g["stderr"][()]
    return FitResult(
        model=str(g.attrs["model"]),
        parameters={n: (float(v), float(e)) for n, v, e in zip(names, values, errs, strict=True)},
        covariance=g["covariance"][()],
        free=tuple(_read_strings(g["free"])),
        chi2=float(g.attrs["chi2"]),
        dof=int(g.attrs["dof"]),
        curves={k: ds[()] for k, ds in g["curves"].items()},
        warnings=list(_attr_json(g.attrs["warnings"])),
        info=dict(_attr_json(g.attrs["info"])),
    )


def read_profile_root(root, path: str | Path) -> ProfileSet:
    try:
        layers = root["layers"]
        y = layers["y"][()]
        fields = {}
        for name, g in layers.items():
            if name in ("y", "diagnostics"):
                continue
            fields[name] = Field(
                mean=g["mean"][()],
                stderr=g["stderr"][()],
                count=g["count"][()],
                units=str(g.attrs.get("units", "")),
                long_name=str(g.attrs.get("long_name", "")),
            )
        scene_g = root["scene"]
        scene = SceneMeta(**{k: float(scene_g[k][()]) for k in SCENE_SPECS})
        diag = layers["diagnostics"].attrs if "diagnostics" in layers else {}
        return ProfileSet(
            y=y,
            fields=fields,
            scene=scene,
            layer_width=float(layers.attrs["layer_width"]),
            origin=str(layers.attrs["origin"]),
            t_start=float(layers.attrs["t_start"]),
            t_end=float(layers.attrs["t_end"]),
            n_frames=int(layers.attrs["n_frames"]),
            source={k: _attr_json(v) for k, v in root["source"].attrs.items()},
            fits={k: _read_fit(g) for k, g in root["fits"].items()},
            provenance={k: _attr_json(v) for k, v in root["provenance"].attrs.items()},
            attrs={k: _attr_json(v) for k, v in diag.items()},
            covariance=_read_covariance(root),
        )
    except KeyError as exc:
        raise InputFileError(path, f"incomplete profile set: missing {exc}") from None


def read_profiles(path: str | Path, scene_overrides: dict[str, float] | None = None) -> ProfileSet:
    """Read a profile set from an HDF5 profile file, a run file with /profiles, or a CSV file."""
    p = Path(path)
    if not p.exists():
        raise InputFileError(p, "file not found")
    if not is_hdf5(p):
        return read_profiles_csv(p, scene_overrides=scene_overrides)
    h5py = _h5py()
    try:
        f = h5py.File(p, "r")
    except OSError as exc:
        raise InputFileError(p, f"cannot open as HDF5 ({exc})") from None
    from granflow.reading import hdf5_errors

    with hdf5_errors(p), f:
        profiles = read_profile_root(find_profile_root(f, p), p)
    for key, value in (scene_overrides or {}).items():
        if value is not None:
            setattr(profiles.scene, key, float(value))
    return profiles


@contextlib.contextmanager
def _editing(path: str | Path):
    """The profile root of a copy of the file at ``path``, renamed over it when the block
    ends without error (copy, modify, rename: an interrupted write never damages it)."""
    h5py = _h5py()
    p = Path(path)
    with atomic_output(p) as tmp:
        shutil.copyfile(p, tmp)
        with h5py.File(tmp, "r+") as f:
            yield find_profile_root(f, p)


def add_fit(path: str | Path, fit: FitResult) -> None:
    """Add (or replace) ``fit`` in the profile file at ``path``."""
    with _editing(path) as root:
        _write_fit(root.require_group("fits"), fit, root["layers"]["y"])


#: the measured coefficients' units (2D: stress per length m/tau^2, u' 1/tau, omega' 1/(sigma tau))
COEFFICIENT_UNITS = {
    "mu": ("m/tau", "shear viscosity mu = (S_xy + S_yx) / (2 u')"),
    "mu_r": ("m/tau", "rotational viscosity mu_r = (S_yx - S_xy) / (2 (u' + 2 omega))"),
    "mu_B": ("m*sigma^2/tau", "couple-stress viscosity mu_B = C_yz / omega'"),
    "alpha": ("1", "alpha(y) = mu_r / mu"),
    "beta": ("1", "beta(y) = mu_B / (mu sigma^2)"),
}


def add_constitutive(path: str | Path, coefficients) -> None:
    """Store (or replace) the measured constitutive coefficients
    (:class:`granflow.constitutive.Coefficients`) in the profile file at ``path``, beside its
    layers, as :func:`add_fit` does."""
    with _editing(path) as root:
        if "constitutive" in root:
            del root["constitutive"]
        g = root.create_group("constitutive")
        y = root["layers"]["y"]
        for key, (value, err) in coefficients.summary.items():
            g.attrs[key] = float(value)
            g.attrs[f"{key}_stderr"] = float(err)
        g.attrs["h"] = float(coefficients.h)
        g.attrs["notes"] = _str_attr(list(coefficients.notes))
        for name, est in coefficients.layers.items():
            units, long_name = COEFFICIENT_UNITS[name]
            c = g.create_group(name)
            c.attrs["units"], c.attrs["long_name"] = units, long_name
            for part, data in (("mean", est.mean), ("stderr", est.stderr)):
                _dataset(c, part, np.asarray(data, float), units, f"{long_name}: {part}")
                c[part].dims[0].attach_scale(y)
            _dataset(c, "resolved", np.asarray(est.resolved, bool), "1",
                     "its denominator differs from 0 by >= 4 standard errors")  # fmt: skip
        k = g.create_group("kinetic")
        for name, data in coefficients.kinetic.items():
            _dataset(k, name, np.asarray(data, float), COEFFICIENT_UNITS[name][0],
                     f"{name}: the paper's kinetic-theory estimate, eq. (mumu)")  # fmt: skip


# ----------------------------------------------------------------------------- CSV
def _fmt(x: float) -> str:
    # repr round-trips every float64 exactly; empty cells are empty layers
    return "" if not math.isfinite(x) else repr(float(x))


def profiles_to_csv_text(profiles: ProfileSet) -> str:
    out = io.StringIO()
    s = profiles.scene
    meta = {
        "sin_theta": s.sin_theta,
        "g": s.g,
        "diameter": s.diameter,
        "mass": s.mass,
        "layer_width": profiles.layer_width,
        "t_start": profiles.t_start,
        "t_end": profiles.t_end,
        "n_frames": profiles.n_frames,
    }
    out.write(f"# granflow profiles, schema {SCHEMA_VERSION}; units: m, sigma, tau\n")
    for key, value in meta.items():
        text = repr(float(value)) if isinstance(value, float) else str(value)
        out.write(f"# {key} = {text}\n")
    cg = profiles.attrs.get("cg_width")
    if isinstance(cg, (int, float)) and cg > 0:
        out.write(f"# cg_width = {float(cg)!r}\n")
    out.write(f"# origin = {profiles.origin}\n")
    present = [name for name in CSV_FIELDS if name in profiles.fields]
    header = ["y"] + [c for name in present for c in (name, f"{name}_err")]
    out.write(",".join(header) + "\n")
    for i, y in enumerate(profiles.y):
        row = [_fmt(y)]
        for name in present:
            f = profiles.fields[name]
            row += [_fmt(f.mean[i]), _fmt(f.stderr[i])]
        out.write(",".join(row) + "\n")
    return out.getvalue()


def write_profiles_csv(path: str | Path, profiles: ProfileSet) -> None:
    """Write the CSV exchange format (``docs/schema.md``): metadata comments, then columns."""
    text = profiles_to_csv_text(profiles)
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def _csv_values(p: Path, header: list[str], rows: list[tuple[int, list[str]]]) -> np.ndarray:
    """The cells as floats (empty cells NaN). A ``nan`` cell is read as an empty one, with a
    warning naming its lines (granflow writes empty layers as empty cells, never ``nan``);
    ``inf`` is an error."""
    data = np.full((len(rows), len(header)), np.nan)
    nan_lines: list[int] = []
    for i, (lineno, cells) in enumerate(rows):
        if len(cells) != len(header):
            raise InputFileError(
                p,
                f"{len(cells)} values, expected {len(header)} (one per header column)",
                line=lineno,
            )
        for j, cell in enumerate(cells):
            cell = cell.strip()
            if cell == "":
                continue
            try:
                value = float(cell)
            except ValueError:
                raise InputFileError(
                    p, f"column {header[j]!r}: {cell!r} is not a number", line=lineno
                ) from None
            if math.isnan(value) and header[j] != "y":
                if not nan_lines or nan_lines[-1] != lineno:
                    nan_lines.append(lineno)
                continue
            if math.isinf(value):
                raise InputFileError(
                    p, f"column {header[j]!r}: {cell!r} is not a finite number", line=lineno
                )
            data[i, j] = value
    if nan_lines:
        shown = ", ".join(map(str, nan_lines[:10]))
        more = f" and {len(nan_lines) - 10} more" if len(nan_lines) > 10 else ""
        warnings.warn(
            f"{p}: 'nan' cells on line{'s' if len(nan_lines) > 1 else ''} {shown}{more} are "
            "read as empty cells (no data for that field in that layer)",
            InputWarning,
            stacklevel=3,
        )
    return data


#: allowed ranges of the numeric CSV metadata: key -> (test, what is allowed)
_META_RANGES = {
    "sin_theta": (lambda v: -1 < v < 1, "between -1 and 1"),
    "g": (lambda v: v > 0, "positive"),
    "diameter": (lambda v: v > 0, "positive"),
    "mass": (lambda v: v > 0, "positive"),
    "layer_width": (lambda v: v > 0, "positive"),
    "n_frames": (lambda v: v >= 0, "zero or more"),
}


def _csv_meta_value(p: Path, key: str, raw: str, lineno: int) -> Any:
    kind = CSV_META[key]
    try:
        value = kind(raw)
    except ValueError:
        raise InputFileError(
            p, f"{key} = {raw!r} is not a valid {kind.__name__}", line=lineno
        ) from None
    if kind is float and not math.isfinite(value) and key not in ("t_start", "t_end"):
        raise InputFileError(p, f"{key} = {raw!r} is not a finite number", line=lineno)
    check = _META_RANGES.get(key)
    if check is not None and not check[0](value):
        raise InputFileError(p, f"{key} = {raw!r} must be {check[1]}", line=lineno)
    return value


_META_LINE = re.compile(r"#\s*([A-Za-z_][A-Za-z0-9_]*)\s*=\s*(.*?)\s*$")


def read_profiles_csv(
    path: str | Path, scene_overrides: dict[str, float] | None = None
) -> ProfileSet:
    """Read the CSV exchange format. Options in ``scene_overrides`` beat the file's comments."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputFileError(p, "neither HDF5 nor UTF-8 CSV text") from None
    meta: dict[str, Any] = {}
    rows: list[tuple[int, list[str]]] = []
    header: list[str] | None = None
    header_line = 0
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            m = _META_LINE.fullmatch(stripped)
            if m and header is None:
                key, raw = m.group(1), m.group(2)
                if key not in CSV_META:
                    raise InputFileError(
                        p,
                        f"unknown metadata key {key!r}; known keys: {', '.join(CSV_META)}",
                        line=lineno,
                    )
                meta[key] = _csv_meta_value(p, key, raw, lineno)
            continue
        cells = next(csv.reader([stripped]))
        if header is None:
            header, header_line = [c.strip() for c in cells], lineno
            continue
        rows.append((lineno, cells))
    if header is None:
        raise InputFileError(
            p, "no header line; expected y,n,n_err,u,u_err,omega,omega_err,T,T_err"
        )
    allowed = {"y"} | {c for n in CSV_FIELDS for c in (n, f"{n}_err")}
    unknown = [c for c in header if c not in allowed]
    if unknown or "y" not in header or len(set(header)) != len(header):
        problem = (
            f"unknown column(s) {', '.join(map(repr, unknown))}"
            if unknown
            else ("no 'y' column" if "y" not in header else "duplicate columns")
        )
        raise InputFileError(
            p,
            f"{problem}; the header is y,n,n_err,u,u_err,omega,omega_err,T,T_err "
            "(the *_err columns optional, fields in any order)",
            line=header_line,
        )
    orphans = [c for c in header if c.endswith("_err") and c[:-4] not in header]
    if orphans:
        raise InputFileError(p, f"{orphans[0]!r} without its value column", line=header_line)
    if not rows:
        raise InputFileError(
            p, "a header but no data rows: expected one row per layer after it", line=header_line
        )
    data = _csv_values(p, header, rows)
    col = {name: data[:, j] for j, name in enumerate(header)}
    missing_y = np.flatnonzero(~np.isfinite(col["y"]))
    if missing_y.size:
        raise InputFileError(
            p, "every row needs a finite y (layer centre)", line=rows[int(missing_y[0])][0]
        )
    if len(rows) > 1 and np.any(np.diff(col["y"]) <= 0):
        k = int(np.flatnonzero(np.diff(col["y"]) <= 0)[0]) + 1
        raise InputFileError(p, "y must increase strictly from row to row", line=rows[k][0])
    fields = {}
    for name in CSV_FIELDS:
        if name in col:
            err = col.get(f"{name}_err")
            fields[name] = Field.known(
                name,
                col[name],
                stderr=err,
                count=np.where(np.isfinite(col[name]), np.nan, 0.0),  # NaN: count unknown
            )
    scene_values = {k: meta[k] for k in SCENE_SPECS if k in meta}
    for key, value in (scene_overrides or {}).items():
        if value is not None:
            scene_values[key] = float(value)
    if "sin_theta" not in scene_values:
        raise InputFileError(
            p, "no inclination: add a comment line '# sin_theta = 0.45' or pass --sin-theta"
        )
    layer_width, sampling = _csv_sampling(meta, col["y"])
    return ProfileSet(
        y=col["y"],
        fields=fields,
        scene=SceneMeta(**scene_values),
        layer_width=layer_width,
        origin=meta.get("origin", "as given in the CSV file"),
        t_start=meta.get("t_start", float("nan")),
        t_end=meta.get("t_end", float("nan")),
        n_frames=meta.get("n_frames", 0),
        source={"kind": "csv", "inputs": [str(p)]},
        attrs=sampling,
    )


def _csv_sampling(meta: dict[str, Any], y: np.ndarray) -> tuple[float, dict[str, Any]]:
    """Layer width and how the values were measured, from the ``# layer_width`` (and
    ``# cg_width``) comments: with ``layer_width`` the rows are layer averages (Gaussian
    coarse-grained with ``cg_width``); without it they are point values at y (fits then
    evaluate models at y) and the width is the median row spacing, for finite differences."""
    if "layer_width" in meta:
        attrs: dict[str, Any] = {"sampling": "layers"}
        if "cg_width" in meta:
            attrs["cg_width"] = meta["cg_width"]
        return meta["layer_width"], attrs
    spacing = float(np.median(np.diff(y))) if y.size > 1 else 1.0
    return spacing, {"sampling": "points"}
