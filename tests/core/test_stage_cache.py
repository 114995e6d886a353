from granflow.reproduce.cache import StageCache, input_hash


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
    first = input_hash({"scene": f})
    f.write_text("a = 2")
    assert input_hash({"scene": f}) != first
    assert input_hash({"x": [1, 2], "y": {"b": 1, "a": 2}}) == input_hash(
        {"y": {"a": 2, "b": 1}, "x": [1, 2]}
    )
