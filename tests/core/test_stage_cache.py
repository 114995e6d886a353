from granflow.cache import StageCache, content_key


def test_reuses_until_inputs_or_outputs_change(tmp_path):
    cache = StageCache(tmp_path)
    out = tmp_path / "out.txt"
    calls = []

    def work():
        calls.append(1)
        out.write_text(f"run {len(calls)}")
        return {"n": len(calls)}

    assert cache.run("s", {"a": 1}, [out], work) == (False, {"n": 1})
    assert cache.run("s", {"a": 1}, [out], work) == (True, {"n": 1})
    assert cache.run("s", {"a": 2}, [out], work) == (False, {"n": 2})
    out.write_text("tampered")
    assert cache.run("s", {"a": 2}, [out], work)[0] is False
    assert cache.run("s", {"a": 2}, [out], work, force=True)[0] is False
    assert len(calls) == 4


def test_hash_covers_file_contents(tmp_path):
    f = tmp_path / "scene.toml"
    f.write_text("a = 1")
    first = content_key({"scene": f})
    f.write_text("a = 2")
    assert content_key({"scene": f}) != first
    assert content_key({"x": [1, 2], "y": {"b": 1, "a": 2}}) == content_key(
        {"y": {"a": 2, "b": 1}, "x": [1, 2]}
    )


def test_a_key_is_exact_and_does_not_depend_on_where_it_is_made():
    """Floats by their exact value (repr), tuples as lists; the same sweep key as before the
    two caches were one (a recorded key of a resolved scene)."""
    assert content_key({"x": 0.1}) != content_key({"x": 0.1 + 1e-17 * 8})
    assert content_key({"x": (1, 2)}) == content_key({"x": [1, 2]})
    assert content_key({"a": 1}) == "015abd7f5cc57a2dd94b7590f04ad808"
