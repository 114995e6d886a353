"""Plugin discovery through entry points, with fake entry points (no installs needed)."""

import sys
import types
from importlib.metadata import EntryPoint

import pytest

from granflow import plugin as registry
from granflow.errors import PluginNotFoundError
from granflow.plugin import Model, PluginConfig


class GoodModel(Model):
    name = "good"
    capabilities = frozenset({"u"})
    description = "a fake model"


class NotAModel:
    pass


@pytest.fixture
def fake_entry_points(monkeypatch):
    module = types.ModuleType("granflow_fake_plugins")
    module.GoodModel = GoodModel
    module.NotAModel = NotAModel
    monkeypatch.setitem(sys.modules, "granflow_fake_plugins", module)
    eps = {
        "granflow.models": (
            EntryPoint("good", "granflow_fake_plugins:GoodModel", "granflow.models"),
            EntryPoint("broken", "granflow_missing_module:Thing", "granflow.models"),
            EntryPoint("wrong-type", "granflow_fake_plugins:NotAModel", "granflow.models"),
        )
    }
    monkeypatch.setattr(registry, "_entry_points", lambda group: eps.get(group, ()))
    registry.clear_cache()
    yield
    registry.clear_cache()


def test_good_plugin_found_and_broken_ones_warned(fake_entry_points):
    with pytest.warns(RuntimeWarning) as record:
        plugins = registry.available("model")
    assert plugins == {"good": GoodModel}
    messages = " ".join(str(w.message) for w in record)
    assert "'broken'" in messages and "ModuleNotFoundError" in messages
    assert "'wrong-type'" in messages and "not a subclass of granflow.plugin.Model" in messages


def test_discovery_is_cached(fake_entry_points):
    with pytest.warns(RuntimeWarning):
        first = registry._load_group("model")
    assert registry._load_group("model") is first


def test_unknown_name_lists_installed(fake_entry_points):
    with pytest.warns(RuntimeWarning), pytest.raises(PluginNotFoundError) as err:
        registry.get("model", "micropolr")
    assert "no model plugin named 'micropolr'" in str(err.value)
    assert "installed model plugins: good" in str(err.value)


def test_broken_plugin_requested_by_name_says_it_failed(fake_entry_points):
    with pytest.warns(RuntimeWarning), pytest.raises(PluginNotFoundError, match="failed to load"):
        registry.get("model", "broken")


def test_infos_include_failures(fake_entry_points):
    with pytest.warns(RuntimeWarning):
        infos = {i.name: i for i in registry.plugin_infos("model")}
    assert infos["good"].error is None
    assert infos["good"].capabilities == ("u",)
    assert infos["good"].description == "a fake model"
    assert infos["broken"].error.startswith("ModuleNotFoundError")


def test_plugin_config_forbids_unknown_keys():
    class C(PluginConfig):
        a: int = 1

    with pytest.raises(Exception, match="Extra inputs are not permitted"):
        C.model_validate({"b": 2})


def test_unknown_kind():
    with pytest.raises(ValueError, match="kinds are engine, reader, model"):
        registry.available("solver")


BUILTINS = {
    "engine": {"dem"},
    "reader": {"granflow", "h5md", "lammps-dump", "mercurydpm"},
    "model": {"density", "navier-stokes", "micropolar"},
}


@pytest.mark.parametrize("kind", sorted(BUILTINS))
def test_builtins_are_registered_through_entry_points(kind):
    """The built-ins come from this package's own entry points, like any third-party plugin."""
    registry.clear_cache()
    infos = {i.name: i for i in registry.plugin_infos(kind)}
    assert BUILTINS[kind] <= set(infos)
    for name in BUILTINS[kind]:
        assert infos[name].package == "granflow"
        assert infos[name].error is None, infos[name].error


def test_provenance_versions_come_from_the_entry_points_that_gave_the_classes():
    """A run records the version of each plugin it used, found without importing the others:
    the entry point (of the class's own kind) whose imported value is that class."""
    from importlib.metadata import version

    from granflow.plugin import Engine
    from granflow.provenance import plugin_versions

    registry.clear_cache()
    dem, micropolar = registry.get("engine", "dem"), registry.get("model", "micropolar")
    ours = f"granflow {version('granflow')}"
    # "dem" also names a set of bench knobs: a different class, so not recorded for the engine
    assert plugin_versions([dem, micropolar]) == {"engine:dem": ours, "model:micropolar": ours}

    class SameName(Engine):  # no entry point gave this class
        name = "dem"

    assert plugin_versions([SameName]) == {}


# ------------------------------------------------------------------ light declarations
LAZY_PACKAGE = {
    "granflow_fake_lazy/__init__.py": """
from granflow.plugin import Reader, lazy_import


class LazyReader(Reader):
    name = "lazy"
    Config = lazy_import("granflow_fake_lazy.impl:LazyConfig")
    capabilities = frozenset({"spin"})
    description = "declared here, implemented in .impl"
    implementation = "granflow_fake_lazy.impl:LazyReaderImpl"
""",
    "granflow_fake_lazy/impl.py": """
from granflow.plugin import PluginConfig
from granflow_fake_lazy import LazyReader


class LazyConfig(PluginConfig):
    suffix: str = ".lazy"


class LazyReaderImpl(LazyReader):
    @classmethod
    def can_read(cls, path):
        return str(path).endswith(".lazy")

    def frames(self, paths, config):
        yield from ()
""",
}


@pytest.fixture
def lazy_package(tmp_path, monkeypatch):
    for name, text in LAZY_PACKAGE.items():
        (tmp_path / name).parent.mkdir(exist_ok=True)
        (tmp_path / name).write_text(text)
    monkeypatch.syspath_prepend(str(tmp_path))
    ep = EntryPoint("lazy", "granflow_fake_lazy:LazyReader", "granflow.readers")
    monkeypatch.setattr(
        registry, "_entry_points", lambda g: (ep,) if g == "granflow.readers" else ()
    )
    registry.clear_cache()
    yield
    registry.clear_cache()
    for module in ("granflow_fake_lazy", "granflow_fake_lazy.impl"):
        sys.modules.pop(module, None)


def test_a_declaration_is_listed_without_its_implementation(lazy_package):
    (info,) = registry.plugin_infos("reader")
    assert (info.name, info.capabilities, info.error) == ("lazy", ("spin",), None)
    assert "granflow_fake_lazy" in sys.modules and "granflow_fake_lazy.impl" not in sys.modules
    cls = registry.get("reader", "lazy")
    assert registry.installed_as(cls) == ("reader", "?", "?")  # nothing imported to find it
    assert "granflow_fake_lazy.impl" not in sys.modules


def test_a_declaration_gives_its_implementation_on_first_use(lazy_package):
    import pickle

    cls = registry.get("reader", "lazy")
    impl = sys.modules["granflow_fake_lazy"].LazyReader.implementation_class()
    assert cls.Config.__name__ == "LazyConfig" and cls.Config().suffix == ".lazy"
    reader = cls()
    assert type(reader) is impl and isinstance(reader, cls)
    assert type(pickle.loads(pickle.dumps(reader))) is impl
    assert cls.can_read("run.lazy") and not cls.can_read("run.h5")  # the implementation's sniff
    assert list(reader.frames([], cls.Config())) == []
    # provenance names the entry point that gave the class, from an instance's type too
    assert registry.installed_as(type(reader)) == registry.installed_as(cls) == ("reader", "?", "?")


def test_a_plugin_without_implementation_is_its_own():
    assert GoodModel.implementation_class() is GoodModel and type(GoodModel()) is GoodModel
    assert issubclass(GoodModel.Config, PluginConfig)  # the base's, imported on first use


@pytest.mark.parametrize("kind", sorted(registry.KINDS))
def test_builtin_declarations_name_implementations_that_subclass_them(kind):
    from granflow.config import StrictModel

    registry.clear_cache()
    for name, cls in registry.available(kind).items():
        impl = cls.implementation_class()
        assert issubclass(impl, cls), name
        assert type(cls()) is impl, name
        assert issubclass(cls.Config, StrictModel) and impl.Config is cls.Config, name
        # the declaration is the one place of the metadata `granflow plugins` shows
        for attr in ("name", "capabilities", "description"):
            assert attr not in vars(impl) or impl is cls, (name, attr)
        assert registry.installed_as(impl) == registry.installed_as(cls) is not None, name


def test_the_dem_engines_declared_effects_are_its_effects_tables():
    """granflow_dem.engine writes the table's effects out, so listing plugins need not import
    the table (numpy); they must stay the same."""
    from granflow_dem.effects import CAPABILITIES
    from granflow_dem.engine import EFFECTS

    assert EFFECTS == CAPABILITIES
