"""Maps streamed to disk (``stiffness_map(..., out=PATH)``, ``pkmstiff map -o``) and maps
memory-mapped from their file (``load_map(path, mmap=True)``).

The reference is the in-memory map of the same points and options and the ``.npz`` that
:meth:`StiffnessMap.save` writes from it: a streamed file must hold the same members with the same
dtypes, shapes and bytes (``meta`` equal but for the run time), and the map returned must equal the
in-memory one array by array and in its statistics, summary and CSV.
"""

from __future__ import annotations

import errno
import io
import json
import os
import tracemalloc
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest

import pkmstiff
from pkmstiff import PkmstiffError
from pkmstiff import maps as M
from pkmstiff.cli import main
from pkmstiff.maps import MATRICES, box_grid, load_map, stiffness_map
from pkmstiff.maps import blocks as maps_blocks  # block size read by the statistics
from pkmstiff.maps import indices as maps_indices
from pkmstiff.maps import npz as maps_npz  # the .npz writer of streamed maps
from pkmstiff.maps import run as maps_run  # the module whose _evaluate_chunk stiffness_map calls

ROOT = Path(__file__).resolve().parents[1]
PUU = ROOT / "examples" / "orthoglide_3puu.yaml"
PRPAR = ROOT / "examples" / "orthoglide_3prpar.yaml"
HEXAPOD = ROOT / "examples" / "gough_stewart_6ups.yaml"
WRENCH = np.array([100.0, -50.0, 200.0, 2000.0, 0.0, -1000.0])
BOX = box_grid(-300, 300, -300, 300, -300, 300, 5)     # 125 points, the corners unreachable


# == helpers =======================================================================================
def npz_members(path) -> dict:
    """{member: array} of a .npz, ``meta`` parsed from JSON and without the run time."""
    with np.load(path, allow_pickle=False) as z:
        out = {k: z[k] for k in z.files}
    meta = json.loads(str(out["meta"]))
    meta.pop("elapsed")
    out["meta"] = meta
    return out


def assert_same_files(a_path, b_path):
    a, b = npz_members(a_path), npz_members(b_path)
    assert sorted(a) == sorted(b)
    assert a.pop("meta") == b.pop("meta")
    for k, v in a.items():
        w = b[k]
        assert (v.dtype, v.shape) == (w.dtype, w.shape), k
        assert v.tobytes() == w.tobytes(), f"{k} differs"


def assert_same_maps(a, b):
    """Equal bit for bit: every array (NaNs included), the masks and the metadata but the time."""
    for name in ("points", "rotation", "evaluated", "reachable", "singular", "rank",
                 "loaded_converged", "stable"):
        x, y = getattr(a, name), getattr(b, name)
        if x is None or y is None:
            assert x is None and y is None, name
            continue
        x, y = np.asarray(x), np.asarray(y)
        assert (x.dtype, x.shape, x.tobytes()) == (y.dtype, y.shape, y.tobytes()), name
    for group in ("indices", "vectors", "matrices"):
        x, y = getattr(a, group), getattr(b, group)
        assert list(x) == list(y), group
        for k in x:
            u, v = np.asarray(x[k]), np.asarray(y[k])
            assert (u.dtype, u.shape, u.tobytes()) == (v.dtype, v.shape, v.tobytes()), k
    ma, mb = a._meta(), b._meta()
    ma.pop("elapsed"), mb.pop("elapsed")
    assert ma == mb


def part_files(directory):
    return sorted(p.name for p in Path(directory).iterdir() if p.name.endswith(".part"))


class StopAfter:
    """A progress callback that raises KeyboardInterrupt at its k-th call."""

    def __init__(self, k):
        self.k, self.calls = k, 0

    def __call__(self, done, total):
        self.calls += 1
        if self.calls == self.k:
            raise KeyboardInterrupt


def quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return fn(*args, **kwargs)


@pytest.fixture(scope="module")
def hexapod():
    return pkmstiff.load(HEXAPOD)


@pytest.fixture(scope="module")
def reference(puu, tmp_path_factory):
    """The in-memory map of BOX with a wrench, in 18 chunks, and the file save() writes."""
    m = stiffness_map(puu, BOX, wrench=WRENCH, chunk=7)
    path = m.save(tmp_path_factory.mktemp("ref") / "ref.npz")
    return m, path


@pytest.fixture(scope="module")
def streamed(puu, tmp_path_factory):
    path = tmp_path_factory.mktemp("streamed") / "s.npz"
    return stiffness_map(puu, BOX, wrench=WRENCH, chunk=7, out=path), path


# == the streamed file and map equal the in-memory ones ============================================
def test_streamed_file_equals_the_saved_in_memory_map(reference, streamed):
    ref, ref_path = reference
    m, path = streamed
    assert 0 < ref.valid.sum() < len(ref) and (~ref.reachable).any()   # both kinds of points
    assert_same_files(ref_path, path)
    assert_same_maps(ref, m)
    assert_same_maps(ref, load_map(path))
    with zipfile.ZipFile(path) as zf:
        assert zf.testzip() is None                                      # every CRC right
        assert all(i.compress_type == zipfile.ZIP_STORED for i in zf.infolist())
        assert zf.namelist()[-1] == "meta.npy"
    assert part_files(path.parent) == []


@pytest.mark.parametrize("robot_name, points, options", [
    ("puu", BOX, dict(matrices=(), dtype="float32", chunk=50)),
    ("puu", BOX, dict(rotation=np.zeros((125, 3)), matrices=("stiffness",), chunk=64)),
    ("puu", BOX, dict(wrench=WRENCH, dtype="float32", chunk=1000)),
    ("puu", np.array([[0.0, 0.0, 0.0], [60.0, 10.0, -20.0], [400.0, 0.0, 0.0], [-30.0, 10.0, 0.0],
                      [20.0, 20.0, 20.0]]),
     dict(wrench=WRENCH, loaded=True, matrices=MATRICES, chunk=2)),
    ("hexapod", np.array([[0.0, 0.0, 700.0], [0.0, 0.0, 0.0], [20.0, -10.0, 650.0],
                          [5.0, 5.0, 0.0]]), dict(wrench=WRENCH, chunk=3)),
])
def test_streamed_equals_in_memory_for_all_options(robot_name, points, options, puu, hexapod,
                                                   tmp_path):
    robot = {"puu": puu, "hexapod": hexapod}[robot_name]
    ref = stiffness_map(robot, points, **options)
    m = stiffness_map(robot, points, out=tmp_path / "s.npz", **options)
    assert_same_files(ref.save(tmp_path / "ref.npz"), tmp_path / "s.npz")
    assert_same_maps(ref, m)
    np.testing.assert_array_equal(m.status, ref.status)
    assert m.statistics() == ref.statistics()
    if robot_name == "hexapod":
        assert m.singular.any()
        np.testing.assert_array_equal(m.valid_mask("stiffness"), ref.valid_mask("stiffness"))
        np.testing.assert_array_equal(m.valid_mask("compliance"), ref.valid_mask("compliance"))


def test_a_streamed_map_is_memory_mapped_read_only(reference, streamed):
    ref, _ = reference
    m, path = streamed
    for a in [m.points, *m.indices.values(), *m.vectors.values(), *m.matrices.values()]:
        assert isinstance(a, np.memmap) and not a.flags.writeable
        assert Path(a.filename) == path.resolve()
        assert a.offset % 64 == 0 and a.flags.aligned
    for a in (m.evaluated, m.reachable, m.singular, m.rank):
        assert not isinstance(a, np.memmap)
    with pytest.raises(ValueError):
        m.indices["c_tx"][0] = 1.0
    # everything derived works and agrees exactly
    assert m.statistics() == ref.statistics()
    assert m.counts() == ref.counts()
    for name in [*ref.indices, *ref.vectors, *ref.matrices]:
        np.testing.assert_array_equal(m.valid_mask(name), ref.valid_mask(name), err_msg=name)
    g, h = m.grid("c_tz"), ref.grid("c_tz")
    np.testing.assert_array_equal(g.mask, h.mask)
    np.testing.assert_array_equal(g.filled(0.0), h.filled(0.0))
    assert_same_maps(m.slice_plane("z=0"), ref.slice_plane("z=0"))
    first = lambda text: text.split("\n", 1)[1]            # noqa: E731 (line 0 has the run time)
    assert first(m.summary()) == first(ref.summary())
    np.testing.assert_array_equal(M.index_ratio(m, ref, "c_tx")[ref.valid], 1.0)
    for p in ([60.0, 60.0, 60.0], [-300.0, 290.0, 0.0]):
        assert m.nearest(p) == ref.nearest(p)
        assert m.nearest(p, valid_only=False) == ref.nearest(p, valid_only=False)


def test_statistics_and_masks_in_many_blocks_agree(reference, streamed, monkeypatch):
    """With blocks of 8 values the statistics of a file-backed map are still those of the whole
    arrays (the mean to rounding), and so are those of an in-memory map."""
    ref, _ = reference
    m, _ = streamed
    whole = ref.statistics()
    monkeypatch.setattr(maps_blocks, "_BLOCK_BYTES", 64)
    for mp in (m, ref):
        for name, s in mp.statistics().items():
            w = whole[name]
            assert (s.count, s.min, s.max, s.argmin, s.argmax) == \
                (w.count, w.min, w.max, w.argmin, w.argmax), name
            # the same ~ 125 values summed in blocks of 8 instead of numpy's pairwise sum: |error|
            # <= n EPS max|v| ~ 3e-14 max|v|, i.e. rel 1e-13 for indices of one sign (most:
            # compliances, stiffness eigenvalues); the signed ones (deflection components, ~ 1e-3
            # mm) fall under approx's default abs 1e-12
            assert s.mean == pytest.approx(w.mean, rel=1e-13)
        for name in [*ref.indices, *ref.vectors, *ref.matrices]:
            v = getattr(ref, "indices" if name in ref.indices else
                        "vectors" if name in ref.vectors else "matrices")[name]
            finite = np.isfinite(v).reshape(len(v), -1).all(axis=1)
            np.testing.assert_array_equal(mp.valid_mask(name), ref._group_mask(
                M.INDEX_INFO[name][0] if name in M.INDEX_INFO else M.VECTOR_INFO[name][0]
                if name in M.VECTOR_INFO else maps_indices._MATRIX_GROUP[name]) & finite,
                err_msg=name)


def test_csv_of_a_streamed_map_equals_the_in_memory_csv(reference, streamed, tmp_path):
    ref, _ = reference
    m, _ = streamed
    a = ref.to_csv(tmp_path / "a.csv", matrices=True, block=10).read_text().splitlines()
    b = m.to_csv(tmp_path / "b.csv", matrices=True, block=10).read_text().splitlines()
    assert a[1:] == b[1:] and len(a) == 2 + len(ref)
    meta = [json.loads(line.split(" ", 2)[2]) for line in (a[0], b[0])]
    for d in meta:
        d.pop("elapsed")
    assert meta[0] == meta[1]
    assert_same_maps(ref, load_map(tmp_path / "b.csv"))


# == files =========================================================================================
def test_load_map_with_mmap(reference, streamed, tmp_path):
    ref, ref_path = reference
    _, path = streamed
    for p in (path, ref_path):               # the streamed file, and the one numpy's savez wrote
        back = load_map(p, mmap=True)
        assert isinstance(back.indices["c_tx"], np.memmap)
        assert isinstance(back.matrices["compliance"], np.memmap)
        assert_same_maps(ref, back)
        assert back.statistics() == ref.statistics()
    with pytest.raises(PkmstiffError, match="mmap=True needs a .npz"):
        load_map(ref.to_csv(tmp_path / "m.csv"), mmap=True)
    with np.load(ref_path) as z:
        np.savez_compressed(tmp_path / "c.npz", **{k: z[k] for k in z.files})
    assert_same_maps(ref, load_map(tmp_path / "c.npz"))
    with pytest.raises(PkmstiffError, match="compressed"):
        load_map(tmp_path / "c.npz", mmap=True)
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(PkmstiffError, match="not a readable"):
        load_map(tmp_path / "bad.npz", mmap=True)


def test_saving_a_memory_mapped_map(reference, streamed, tmp_path):
    ref, ref_path = reference
    m, path = streamed
    assert_same_files(ref_path, m.save(tmp_path / "copy.npz"))
    # onto the very file it is mapped from (written by numpy: another layout): replaced by a
    # complete file, and the map, still mapping the old one, reads the same values as before
    own = tmp_path / "own.npz"
    own.write_bytes(ref_path.read_bytes())
    mapped = load_map(own, mmap=True)
    mapped.save(own)
    assert_same_files(ref_path, own)
    assert mapped.statistics() == ref.statistics()
    assert_same_maps(ref, mapped)
    assert mapped.to_csv(tmp_path / "a.csv", matrices=True).read_text().splitlines()[1:] == \
        ref.to_csv(tmp_path / "b.csv", matrices=True).read_text().splitlines()[1:]
    assert part_files(tmp_path) == []


# == interruption ==================================================================================
def test_interrupt_leaves_a_valid_partial_file(puu, tmp_path):
    with pytest.warns(RuntimeWarning, match="interrupted: 80 of 125"):
        m = stiffness_map(puu, BOX, chunk=40, progress=StopAfter(2), out=tmp_path / "s.npz")
    ref = quiet(stiffness_map, puu, BOX, chunk=40, progress=StopAfter(2))
    assert m.interrupted and m.evaluated.sum() == 80 and (m.status[80:] == M.NOT_EVALUATED).all()
    assert np.isnan(m.matrices["compliance"][80:]).all()
    assert_same_maps(ref, m)
    assert_same_files(ref.save(tmp_path / "ref.npz"), tmp_path / "s.npz")
    back = load_map(tmp_path / "s.npz")
    assert back.interrupted and "45 not evaluated" in back.summary()
    assert zipfile.ZipFile(tmp_path / "s.npz").testzip() is None
    assert part_files(tmp_path) == []


def test_interrupt_during_a_chunk_discards_it(puu, tmp_path, monkeypatch):
    real = maps_run._evaluate_chunk
    calls = []

    def interrupt_third(*a, **kw):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*a, **kw)

    monkeypatch.setattr(maps_run, "_evaluate_chunk", interrupt_third)
    m = quiet(stiffness_map, puu, BOX, wrench=WRENCH, chunk=30, out=tmp_path / "s.npz")
    calls.clear()
    ref = quiet(stiffness_map, puu, BOX, wrench=WRENCH, chunk=30)
    np.testing.assert_array_equal(m.evaluated, np.arange(125) < 60)
    assert_same_maps(ref, m)
    assert_same_files(ref.save(tmp_path / "ref.npz"), tmp_path / "s.npz")


@pytest.mark.parametrize("member", [0, 4, 12])
def test_interrupt_while_a_chunk_is_written(puu, tmp_path, monkeypatch, member):
    """KeyboardInterrupt after the k-th result array of the third chunk went to the file (all 13
    of them for k = 12): that chunk is marked not evaluated and NaN in the file, which stays valid
    (its CRCs are those of what it holds)."""
    real = maps_npz._NpzWriter.append
    streamed_calls = []

    def append(self, m, block):
        real(self, m, block)
        if m.name.startswith(("index/", "vector/", "matrix/")) and m.state[0] < m.rows:
            streamed_calls.append(m.name)
            if len(streamed_calls) == 2 * 13 + member + 1:
                raise KeyboardInterrupt

    monkeypatch.setattr(maps_npz._NpzWriter, "append", append)
    m = quiet(stiffness_map, puu, BOX, chunk=20, out=tmp_path / "s.npz")
    assert len(m.indices) + len(m.vectors) + len(m.matrices) == 13
    np.testing.assert_array_equal(m.evaluated, np.arange(125) < 40)
    assert np.isnan(m.indices["c_tx"][40:]).all() and np.isnan(m.matrices["stiffness"][40:]).all()
    monkeypatch.undo()
    ref = quiet(stiffness_map, puu, BOX, chunk=20, progress=StopAfter(2))
    assert_same_maps(ref, m)
    assert_same_files(ref.save(tmp_path / "ref.npz"), tmp_path / "s.npz")
    assert zipfile.ZipFile(tmp_path / "s.npz").testzip() is None


def test_interrupt_can_raise_with_the_partial_map(puu, tmp_path):
    with pytest.raises(KeyboardInterrupt) as exc:
        stiffness_map(puu, BOX, chunk=50, progress=StopAfter(1), on_interrupt="raise",
                      out=tmp_path / "s.npz")
    partial = exc.value.partial_map
    assert partial.interrupted and partial.evaluated.sum() == 50
    assert isinstance(partial.indices["c_tx"], np.memmap)
    assert_same_maps(partial, load_map(tmp_path / "s.npz"))


def test_a_failed_run_leaves_the_old_file_and_no_temporary(puu, tmp_path, monkeypatch):
    target = tmp_path / "m.npz"
    target.write_bytes(b"the previous map")
    real = maps_run._evaluate_chunk
    calls = []

    def fail_second(*a, **kw):
        calls.append(1)
        if len(calls) == 2:
            raise PkmstiffError("boom (test)")
        return real(*a, **kw)

    monkeypatch.setattr(maps_run, "_evaluate_chunk", fail_second)
    with pytest.raises(PkmstiffError, match="boom"):
        stiffness_map(puu, BOX, chunk=50, out=target)
    assert target.read_bytes() == b"the previous map"
    assert part_files(tmp_path) == []


def test_a_full_disk_is_a_clear_error(puu, tmp_path, monkeypatch):
    real = os.pwrite
    calls = []

    def pwrite(fd, data, offset):
        calls.append(1)
        if len(calls) > 40:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, data, offset)

    monkeypatch.setattr(maps_npz.os, "pwrite", pwrite)
    with pytest.raises(PkmstiffError, match="cannot write map .*No space left on device"):
        stiffness_map(puu, BOX, chunk=20, out=tmp_path / "m.npz")
    assert not (tmp_path / "m.npz").exists() and part_files(tmp_path) == []


# == errors before computing =======================================================================
@pytest.fixture
def no_compute(monkeypatch):
    def fail(*a, **kw):
        raise AssertionError("computed before the output was checked")

    monkeypatch.setattr(maps_run, "_evaluate_chunk", fail)


@pytest.mark.parametrize("name, match", [
    ("missing/m.npz", "cannot write map .*No such file or directory"),
    ("adir.npz", "it is a directory"),
    ("m.csv", "out must be a .npz path"),
])
def test_bad_outputs_fail_before_computing(puu, tmp_path, no_compute, name, match):
    (tmp_path / "adir.npz").mkdir()
    with pytest.raises(PkmstiffError, match=match):
        stiffness_map(puu, BOX, out=tmp_path / name)
    assert part_files(tmp_path) == []


def test_not_enough_disk_space_fails_before_computing(puu, tmp_path, no_compute, monkeypatch):
    from collections import namedtuple

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(M.shutil, "disk_usage", lambda p: usage(10**6, 10**6 - 1000, 1000))
    with pytest.raises(PkmstiffError, match="needs .* GB and .* GB free"):
        stiffness_map(puu, box_grid(0, 1, 0, 1, 0, 1, 20), out=tmp_path / "m.npz")
    assert part_files(tmp_path) == []


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0,
                    reason="root may write read-only files")
def test_a_read_only_file_is_not_replaced(puu, tmp_path, no_compute):
    target = tmp_path / "m.npz"
    target.write_bytes(b"keep")
    target.chmod(0o444)
    with pytest.raises(PkmstiffError, match="permission denied"):
        stiffness_map(puu, BOX, out=target)
    assert target.read_bytes() == b"keep"


# == memory ========================================================================================
def test_streamed_memory_does_not_grow_with_the_stored_matrices(puu, tmp_path):
    """Peak traced memory for N1 and N2 points, full matrices in float64 (708 B per point in
    memory): streamed, the increment per point is the masks (a few bytes), not the results."""
    rng = np.random.default_rng(1)

    def peak(n, out):
        pts = rng.uniform(-60.0, 110.0, size=(n, 3))   # inside the workspace
        tracemalloc.start()
        try:
            m = stiffness_map(puu, pts, chunk=256, out=out)
            m.summary()
            return tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()

    n1, n2 = 512, 2560
    per_point = (peak(n2, tmp_path / "b.npz") - peak(n1, tmp_path / "a.npz")) / (n2 - n1)
    stored = M.storage_per_point()
    assert stored > 700
    assert per_point < 40, per_point


def mapped_resident_kb(path) -> int:
    """Resident kB of this process's mappings of the file ``path`` (Linux /proc/self/smaps)."""
    target, total, inside = str(Path(path).resolve()), 0, False
    with open("/proc/self/smaps") as fh:
        for line in fh:
            first = line.split(None, 1)[0]
            if "-" in first and not first.endswith(":"):        # a mapping's header line
                inside = line.rstrip("\n").endswith(" " + target)
            elif inside and first == "Rss:":
                total += int(line.split()[1])
    return total


@pytest.mark.skipif(not Path("/proc/self/smaps").exists(), reason="needs Linux /proc")
def test_summaries_csv_and_save_read_the_file_not_the_mapping(streamed, tmp_path):
    """Pages touched through a mapping count in the process's memory while it lives: the block
    operations read a file-backed map through the file, and leave its mapping untouched."""
    path = tmp_path / "fresh.npz"                   # a file no other map has mapped
    path.write_bytes(streamed[1].read_bytes())
    m = load_map(path, mmap=True)
    m.summary()
    m.statistics()
    m.valid_mask("compliance")
    m.to_csv(tmp_path / "m.csv", matrices=True, block=16)
    m.save(tmp_path / "copy.npz")
    M.index_ratio(m, m, "c_tx")
    m.nearest([0.0, 0.0, 0.0])
    assert mapped_resident_kb(path) == 0
    float(m.matrices["compliance"][-1, 0, 0])        # the check itself sees a touched page
    assert mapped_resident_kb(path) > 0


def test_block_reads_keep_changes_of_a_copy_on_write_mapping(reference, tmp_path):
    """Only read-only mappings have their pages handed back after a block: a copy-on-write one
    would lose its changes."""
    import dataclasses

    ref, _ = reference
    np.save(tmp_path / "c_tx.npy", ref.indices["c_tx"])
    cow = np.load(tmp_path / "c_tx.npy", mmap_mode="c")
    i = int(np.nonzero(ref.valid)[0][-1])
    cow[i] = -1.0                                  # a change in this process's pages only
    m = dataclasses.replace(ref, indices={**ref.indices, "c_tx": cow})
    assert m.statistics()["c_tx"].min == -1.0
    assert cow[i] == -1.0 and m.statistics()["c_tx"].argmin == i


# == the command ===================================================================================
def run_cli(*argv):
    out = io.StringIO()
    code = main([str(a) for a in argv], out=out)
    return code, out.getvalue()


def test_cli_output_is_streamed_and_equals_the_library_map(reference, tmp_path, capsys,
                                                          monkeypatch):
    ref, ref_path = reference
    used = []
    real = M.stiffness_map

    def spy(*a, **kw):
        used.append(kw.get("out"))
        return real(*a, **kw)

    import pkmstiff.maps
    monkeypatch.setattr(pkmstiff.maps, "stiffness_map", spy)
    code, text = run_cli("map", PUU, "--box", -300, 300, -300, 300, -300, 300, "--n", 5,
                         "--wrench", *WRENCH, "--chunk", 7, "-o", tmp_path / "m.npz",
                         "--csv", tmp_path / "m.csv", "--csv-matrices", "--no-progress")
    assert code == 0, capsys.readouterr().err
    assert used == [str(tmp_path / "m.npz")]
    assert f"wrote {tmp_path / 'm.npz'}" in text and f"wrote {tmp_path / 'm.csv'}" in text
    assert_same_files(ref_path, tmp_path / "m.npz")
    assert_same_maps(ref, load_map(tmp_path / "m.csv"))
    assert f"{ref.counts()['ok']} valid" in text
    assert part_files(tmp_path) == []


def test_cli_compare_streams_both_maps(tmp_path, puu, prpar):
    code, text = run_cli("map", PUU, "--plane", "z=0", "--extent", -100, 100, -100, 100,
                         "--n", 3, "--compare", PRPAR, "--no-progress", "-o", tmp_path / "a.npz")
    assert code == 0
    a, b = load_map(tmp_path / "a.npz"), load_map(tmp_path / "a.compare.npz")
    assert (a.robot_name, b.robot_name) == (puu.name, prpar.name)
    plane = M.plane_grid("z=0", (-100, 100, -100, 100), 3)
    assert_same_maps(stiffness_map(puu, plane), a)
    assert_same_maps(stiffness_map(prpar, plane), b)
    assert "Comparison A = " in text and part_files(tmp_path) == []


@pytest.mark.parametrize("make, argv, match", [
    (None, ["-o", "missing/m.npz"], "cannot write map missing/m.npz: no directory 'missing'"),
    ("a.compare.npz", ["-o", "a.npz", "--compare", PRPAR], "a.compare.npz: it is a directory"),
    (None, ["--csv", "missing/m.csv"], "cannot write CSV missing/m.csv"),
])
def test_cli_unwritable_outputs_fail_before_computing(make, argv, match, tmp_path, capsys,
                                                      monkeypatch, no_compute):
    monkeypatch.chdir(tmp_path)
    if make:
        (tmp_path / make).mkdir()
    code, _ = run_cli("map", PUU, "--box", 0, 1, 0, 1, 0, 1, "--n", 2, "--no-progress", *argv)
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("pkmstiff: error: ") and match in err


def test_cli_help_says_that_output_is_streamed(capsys):
    with pytest.raises(SystemExit):
        main(["map", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "streamed to disk while it is computed" in text
    assert "Memory: with -o the results are streamed to OUT.npz chunk by chunk" in text
