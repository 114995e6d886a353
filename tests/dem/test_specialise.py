"""The kernel generator (granflow_dem.specialise) and the effects table it writes from."""

from __future__ import annotations

from granflow_dem import effects, specialise
from granflow_dem.config import SceneConfig
from granflow_dem.effects import kernel_flags


def mn01_flags():
    config = SceneConfig.model_validate({})  # the defaults: the MN01 scene
    return kernel_flags(config, config.particles.count)


def test_the_template_flag_block_is_the_mn01_scenes():
    """kernel/flags.py, the template's copy kept for reading, holds the flags of the default
    scene, one line per row of the effects table, in its order."""
    text = (specialise.TEMPLATE / "flags.py").read_text()
    block = mn01_flags().block()
    assert text.endswith(block)
    names = [line.split(" = ")[0] for line in block.splitlines()]
    assert names == [row.flag for row in effects.TABLE]


def test_a_copy_is_the_template_with_its_flags_written():
    flags = mn01_flags()
    other = type(flags)(**{**flags.__dict__, "friction": False})
    sources = specialise.specialised_sources(other)
    template = {p.name: p.read_text() for p in specialise.TEMPLATE.glob("*.py")}
    assert sources.keys() == template.keys()
    assert "FRICTION = False\n" in sources["flags.py"]
    assert all(sources[n] == template[n] for n in sources if n != "flags.py")


def test_the_hash_covers_every_module_the_template_imports():
    """numba's cache checks only the time stamp of a function's own file, so the copy's name
    hashes every module of the package that the template reaches through its imports."""
    sources = specialise.specialised_sources(mn01_flags())
    reached = {p.name for p in specialise.imported_modules(sources)}
    # the neighbour search, the named tuples and the numba flags; the effects table through
    # _layout, the renumbering's constants through the effects table
    assert {"_kernels.py", "_layout.py", "_flags.py", "effects.py", "reorder.py"} <= reached


def test_the_imports_found_are_remembered_by_the_content_they_come_from(tmp_path, monkeypatch):
    """The parse is remembered in the kernel cache under a hash of the sources and of every
    file of the package: read back the same, and found again for other sources."""
    monkeypatch.setenv("GRANFLOW_KERNEL_CACHE", str(tmp_path))
    sources = specialise.specialised_sources(mn01_flags())
    parsed = specialise._imported_modules(sources)
    assert specialise.imported_modules(sources) == parsed  # parsed, and written
    (memo,) = tmp_path.glob("imports-*.json")
    assert specialise.imported_modules(sources) == parsed  # read back
    # sources that import one more module of the package: another key, parsed again
    more = {**sources, "extra.py": "from granflow_dem import physics\n"}
    assert {p.name for p in specialise.imported_modules(more)} == {
        *(p.name for p in parsed),
        "physics.py",
    }
    assert len(list(tmp_path.glob("imports-*.json"))) == 2


def test_a_scene_without_an_effect_compiles_without_its_row():
    """Each effect row's flag follows the scene's effects list: dropping the effect (and what
    depends on it) turns its flag off, and the engine declares every row's effect."""
    from granflow_dem.engine import DEMEngine

    assert effects.CAPABILITIES <= DEMEngine.capabilities
    full = SceneConfig.model_validate({})
    for row in effects.TABLE:
        if row.effect is None or row.effect == "normal_contact":
            continue
        kept = [e for e in full.effects if e != row.effect]
        config = SceneConfig.model_validate({"effects": kept})
        flags = kernel_flags(config, config.particles.count)
        assert getattr(flags, row.flag.lower()) is False, row.flag


def test_the_laws_clip_and_damping_conventions_share_one_kernel():
    """clip_normal_force and damping_convention are switches of the law (Params), not flags:
    scenes that differ only in them have the same flags, so one compiled kernel. (That the
    kernel follows each switch is physics: tests/dem/test_collisions.py measures the clipped
    restitution and the lammps convention's 0.60 on the base, now with that one kernel.)"""
    from granflow_dem.simulation import Simulation

    flags = set()
    params = set()
    for clip in (False, True):
        for convention in ("per_pair", "lammps"):
            contact = {"clip_normal_force": clip, "damping_convention": convention}
            config = SceneConfig.model_validate({"contact": contact})
            flags.add(kernel_flags(config, config.particles.count))
            prm = Simulation(config, seed=1).params
            params.add((prm.clip_normal_force, prm.lammps_damping))
    assert len(flags) == 1
    assert params == {(c, lam) for c in (False, True) for lam in (False, True)}
    onset_off = SceneConfig.model_validate({"contact": {"onset_quadrature": False}})
    assert kernel_flags(onset_off, onset_off.particles.count) not in flags  # still a flag


def test_only_the_kernels_python_calls_keep_numbas_cpython_wrapper():
    """A kernel compiled without numba's CPython wrapper (``INNER_FLAGS``, granflow_dem/_flags.py)
    takes a null entry point when Python calls it, which kills the process, so each kernel
    that Python code calls must keep it: the ones the engine calls (simulation.py: run_steps,
    rebuild, and serial_step and zeroed_sums through prime_forces) and the ones the tests
    call (near_boundaries, build_pairs). Every other compiled kernel drops it, which is what
    makes a variant compile faster (docs/performance.md, "The test suite's compiles")."""
    from granflow_dem import _kernels
    from granflow_dem.kernel import boundaries, contact, kick, marks, pairs, step
    from numba.core.registry import CPUDispatcher

    called_from_python = {"run_steps", "rebuild", "serial_step", "zeroed_sums",
                          "near_boundaries", "build_pairs"}  # fmt: skip
    compiled = {}  # every kernel of these modules that numba compiles on its own
    for module in (_kernels, boundaries, contact, kick, marks, pairs, step):
        for name, value in vars(module).items():
            own = getattr(value, "py_func", None) is not None and (
                value.py_func.__module__ == module.__name__
            )
            if isinstance(value, CPUDispatcher) and own:
                if value.targetoptions.get("inline", "never") == "never":
                    compiled[name] = not value.targetoptions.get("no_cpython_wrapper", False)
    assert called_from_python <= compiled.keys()
    assert {name for name, wrapped in compiled.items() if wrapped} == called_from_python
    assert len(compiled) > 2 * len(called_from_python)  # the kick, pair and list kernels
