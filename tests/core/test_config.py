"""Config loading: each bad input gets a message naming file, key path, value, what is allowed."""

import tomllib

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydantic import BaseModel, ConfigDict, Field

from granflow.config import (
    apply_overrides,
    load_toml,
    parse_toml,
    resolve_seed,
    to_toml,
    validate,
)
from granflow.errors import ConfigError
from granflow.plugin import resolve_plugin_section


class Contact(BaseModel):
    model_config = ConfigDict(extra="forbid")
    e_n: float = Field(0.7, gt=0, le=1)
    k_n: float = 2e5


class Top(BaseModel):
    model_config = ConfigDict(extra="forbid")
    contact: Contact = Contact()
    n_c: int = Field(50, ge=1)


def test_missing_file_names_the_file(tmp_path):
    with pytest.raises(ConfigError, match=r"nope\.toml: file not found"):
        load_toml(tmp_path / "nope.toml")


def test_malformed_toml_names_the_line(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("a = 1\nb = = 2\nc = 3\n")
    with pytest.raises(ConfigError) as err:
        load_toml(p)
    assert "bad.toml" in str(err.value)
    assert "malformed TOML" in str(err.value)
    assert "line 2" in str(err.value)


def test_unknown_key_lists_allowed_keys():
    with pytest.raises(ConfigError) as err:
        validate(Top, {"contact": {"e_m": 0.5}}, source="scene.toml", prefix="engine")
    msg = str(err.value)
    assert msg.startswith("scene.toml: engine.contact.e_m: unknown key")
    assert "allowed keys here: e_n, k_n" in msg
    assert err.value.key == "engine.contact.e_m"


def test_out_of_range_value_says_what_is_allowed():
    with pytest.raises(ConfigError) as err:
        validate(Top, {"contact": {"e_n": 1.5}}, source="scene.toml")
    msg = str(err.value)
    assert "contact.e_n" in msg
    assert "less than or equal to 1" in msg
    assert "got 1.5" in msg


def test_wrong_type_names_value():
    with pytest.raises(ConfigError, match=r"n_c: .*valid integer.*got 'many'"):
        validate(Top, {"n_c": "many"}, source="s.toml")


def test_several_errors_are_all_reported():
    with pytest.raises(ConfigError) as err:
        validate(Top, {"n_c": 0, "contact": {"e_n": -1}}, source="s.toml")
    assert "also" in str(err.value)


def test_overrides_parse_toml_literals_and_strings():
    data = apply_overrides(
        {"engine": {"contact": {"e_n": 0.7}}},
        ["engine.contact.e_n=0.8", "engine.kind=dem", "run.flags=[1, 2]", "run.on=true"],
    )
    assert data == {
        "engine": {"contact": {"e_n": 0.8}, "kind": "dem"},
        "run": {"flags": [1, 2], "on": True},
    }


@pytest.mark.parametrize("bad", ["novalue", "=3", "a..b=1"])
def test_bad_override_is_explained(bad):
    with pytest.raises(ConfigError, match="KEY.PATH=VALUE"):
        apply_overrides({}, [bad])


def test_override_into_a_value_is_refused():
    with pytest.raises(ConfigError, match="is a value, not a table"):
        apply_overrides({"a": 1}, ["a.b=2"])


def test_overrides_do_not_mutate_input():
    data = {"a": {"b": 1}}
    apply_overrides(data, ["a.b=2"])
    assert data == {"a": {"b": 1}}


def test_unknown_plugin_kind_lists_installed():
    with pytest.raises(ConfigError) as err:
        resolve_plugin_section("model", {"kind": "no-such-model"}, source="f.toml", prefix="model")
    msg = str(err.value)
    assert "f.toml: model.kind" in msg
    assert "no model plugin named 'no-such-model'" in msg
    assert "installed model plugins:" in msg


def test_missing_plugin_kind():
    with pytest.raises(ConfigError, match=r"model.kind: missing 'kind'"):
        resolve_plugin_section("model", {}, source="f.toml", prefix="model")


scalars = st.one_of(
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=False),
    st.booleans(),
    st.text(max_size=20),
)
keys = st.text(alphabet="abcdefghij_-0123456789 .", min_size=1, max_size=8)
tables = st.recursive(
    st.dictionaries(keys, st.one_of(scalars, st.lists(scalars, max_size=3)), max_size=4),
    lambda children: st.dictionaries(keys, children, max_size=3),
    max_leaves=12,
)


@given(tables)
def test_to_toml_round_trips(data):
    assert tomllib.loads(to_toml(data)) == data


def test_to_toml_output_parses_with_parse_toml():
    assert parse_toml(to_toml({"a": {"b": float("inf")}}))["a"]["b"] == float("inf")


def test_seed_drawn_from_entropy_when_unset():
    a, b = resolve_seed(None), resolve_seed(None)
    assert a != b
    assert 0 <= a < 2**63
    assert resolve_seed(7) == 7
    with pytest.raises(ConfigError, match="non-negative integer"):
        resolve_seed(-1)


def test_load_config_merges_defaults_file_and_overrides(tmp_path):
    from granflow.config import load_config

    p = tmp_path / "c.toml"
    p.write_text("[contact]\nk_n = 1e4\n")
    cfg, raw = load_config(p, Top, ["n_c=80"], defaults={"contact": {"e_n": 0.5}})
    assert cfg.contact.e_n == 0.5 and cfg.contact.k_n == 1e4 and cfg.n_c == 80
    assert raw == {"contact": {"e_n": 0.5, "k_n": 1e4}, "n_c": 80}


def test_load_config_error_names_the_file(tmp_path):
    from granflow.config import load_config

    p = tmp_path / "c.toml"
    p.write_text("n_c = -3\n")
    with pytest.raises(ConfigError, match=r"c\.toml: n_c: .*greater than or equal to 1"):
        load_config(p, Top)
