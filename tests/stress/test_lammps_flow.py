"""The exact balances of steady flow down a slope, in dense flows LAMMPS ran (the `lammps` wheel,
in this process) on scenes nothing in granflow was tuned to: two inclinations, two base
geometries (touching base disks of diameter 1, and of diameter 2: a bumpier base), two
restitutions. Read back as real ``dump custom`` and ``dump local`` files, profiled with the
contact stress split along the branch lines (docs/profiles.md):

    S_yx = sin θ W,    S_yy = −cos θ W,    C̄_yz = ∫ (S_xy − S_yx) φ dy    in every dense layer,

within the profiles' own block-averaged errors (3.5 standard errors), those errors a few per
cent (1000 τ of samples: 1.4–5.8 % per layer; the worst layer misses by 6.0 % at 1.9 standard
errors, the mean over the dense layers by 1–2.5 %, docs/profiles.md).

Slow: 1300 τ of LAMMPS for each scene (about a minute or two each on one core)."""

from __future__ import annotations

import warnings

import pytest

from granflow.data import SceneMeta
from granflow.profiling import ProfileSettings, profile_frames

from .balance import SCENES, SNAPSHOTS, assert_dense_flow_balanced
from .lammps_pile import flowing_slope


def _profiles(folder, sin_theta, **scene):
    from granflow_reader_lammps import LammpsDumpConfig, LammpsDumpReader

    atoms, pairs = flowing_slope(folder, sin_theta=sin_theta, **scene)
    cfg = LammpsDumpConfig(base_types=[2], pairs=[pairs], sin_theta=sin_theta)
    frames = LammpsDumpReader().frames([atoms], cfg)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a steadiness warning is checked below, not here
        return profile_frames(frames, ProfileSettings(), SceneMeta(sin_theta=sin_theta))


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SCENES))
def test_a_dense_lammps_flow_carries_its_weight_in_every_layer(name, tmp_path):
    assert_dense_flow_balanced(_profiles(tmp_path, **SCENES[name]), **SNAPSHOTS)
