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
