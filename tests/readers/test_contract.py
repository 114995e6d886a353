"""One contract every reader plugin honours (after MDAnalysis' shared reader test classes).

The class runs over every installed reader; a reader added later is tested as soon as it is
registered and has a writer in ``conftest.written`` (a reader without one fails
``test_has_a_sample``, so none slips through untested).
"""

from __future__ import annotations

import gzip

import numpy as np
import pytest

from granflow import plugin as registry
from granflow.data import Frame, SceneMeta
from granflow.errors import InputFileError

from .reader_writers import READER_CONFIG

READERS = sorted(registry.available("reader"))


def _sorted_by_id_or_position(frame: Frame) -> np.ndarray:
    # readers may reorder particles; compare as sets (lexicographic order of the rows)
    rows = np.column_stack([frame.fixed, frame.position, frame.velocity])
    return rows[np.lexsort(rows.T[::-1])]


@pytest.mark.parametrize("name", READERS)
class TestReaderContract:
    @pytest.fixture
    def reader(self, name):
        return registry.get("reader", name)()

    @pytest.fixture
    def config(self, name):
        cls = registry.get("reader", name)
        return cls.Config.model_validate(READER_CONFIG.get(name, {}))

    def test_has_a_sample(self, name, written):
        assert name in written, f"reader {name} has no sample writer in tests/readers/conftest.py"

    def test_is_a_reader_with_metadata(self, name):
        cls = registry.get("reader", name)
        assert issubclass(cls, registry.Reader)
        assert cls.name == name
        assert cls.description
        cls.Config()  # defaults validate

    def test_can_read_own_format_only(self, name, written):
        cls = registry.get("reader", name)
        assert cls.can_read(written[name])
        for other, path in written.items():
            if other != name:
                assert not cls.can_read(path), f"{name} claims the {other} sample"

    def test_can_read_never_raises(self, name, tmp_path):
        cls = registry.get("reader", name)
        empty = tmp_path / "empty"
        empty.write_bytes(b"")
        garbage = tmp_path / "garbage"
        garbage.write_bytes(bytes(range(256)) * 4)
        bad_gzip = tmp_path / "bad.gz"
        bad_gzip.write_bytes(b"\x1f\x8b" + b"\x00" * 30)
        text = tmp_path / "text.txt"
        text.write_text("hello\nworld\n")
        for p in (tmp_path / "missing", tmp_path, empty, garbage, bad_gzip, text):
            assert cls.can_read(p) is False

    def test_frames_match_what_was_written(self, name, written, small_frames, reader, config):
        frames = list(reader.frames([written[name]], config))
        assert len(frames) == len(small_frames)
        for got, want in zip(frames, small_frames, strict=True):
            assert isinstance(got, Frame)
            n = got.n_particles
            assert got.position.shape == (n, 2) and got.velocity.shape == (n, 2)
            assert got.diameter.shape == (n,) and got.mass.shape == (n,)
            assert got.fixed.dtype == bool and got.fixed.shape == (n,)
            assert got.time == pytest.approx(want.time, rel=1e-12)
            np.testing.assert_array_equal(
                _sorted_by_id_or_position(got), _sorted_by_id_or_position(want)
            )
            np.testing.assert_allclose(got.box.length[0], want.box.length[0])
            if got.omega is not None:
                order_got = np.lexsort(got.position.T[::-1])
                order_want = np.lexsort(want.position.T[::-1])
                np.testing.assert_array_equal(got.omega[order_got], want.omega[order_want])

    def test_frames_in_time_order(self, name, written, reader, config):
        times = [f.time for f in reader.frames([written[name]], config)]
        assert all(b > a for a, b in zip(times, times[1:], strict=False))

    def test_frames_are_streamed(self, name, written, reader, config):
        it = reader.frames([written[name]], config)
        assert iter(it) is it  # a generator, not a list read up front
        first = next(it)
        assert isinstance(first, Frame)

    def test_scene(self, name, written, reader, config):
        scene = reader.scene([written[name]], config)
        assert scene is None or isinstance(scene, SceneMeta)
        if scene is not None:
            assert scene.sin_theta == pytest.approx(0.45)

    def test_missing_file_is_a_clear_error(self, name, tmp_path, reader, config):
        with pytest.raises(InputFileError, match="not found"):
            list(reader.frames([tmp_path / "nope"], config))

    def test_truncated_file_is_a_clear_error(self, name, written, tmp_path, reader, config):
        data = written[name].read_bytes()
        cut = tmp_path / f"cut{written[name].suffix}"
        cut.write_bytes(data[: int(len(data) * 0.6)])
        with pytest.raises(InputFileError) as err:
            list(reader.frames([cut], config))
        assert str(cut) in str(err.value)

    def test_gzip_equals_plain_where_supported(self, name, written, tmp_path, reader, config):
        cls = registry.get("reader", name)
        if "gzip" not in cls.capabilities:
            pytest.skip(f"{name} reads no gzip")
        gz = tmp_path / (written[name].name + ".gz")
        gz.write_bytes(gzip.compress(written[name].read_bytes()))
        assert cls.can_read(gz)
        plain = list(reader.frames([written[name]], config))
        packed = list(reader.frames([gz], config))
        for a, b in zip(plain, packed, strict=True):
            np.testing.assert_array_equal(a.position, b.position)
            np.testing.assert_array_equal(a.velocity, b.velocity)
