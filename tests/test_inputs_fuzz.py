"""Seeded fuzz tests of what the second adversarial run (issue 23) found: mutated videos,
directory trees with links, file names of arbitrary bytes, files that are not what their
extension says, and an interruption at every commit step of every writer. Each case either
works or fails with a clear exception naming the file: never a crash, a hang or a silently
wrong result."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from seqslam_rs import Map, MatchResult, cli, match
from seqslam_rs.demo import make_demo
from seqslam_rs.io import iter_frames, list_images, load_video, read_image

SEEDS = range(12)


@pytest.fixture(scope="module")
def clean_video(tmp_path_factory):
    frames = make_demo(60, seed=5).reference
    path = tmp_path_factory.mktemp("video") / "v.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (frames.shape[2], frames.shape[1]))
    for f in frames:
        w.write(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR))
    w.release()
    return path, load_video(path, progress=False)


@pytest.mark.parametrize("seed", SEEDS)
def test_mutated_videos(clean_video, tmp_path, seed):
    path, clean = clean_video
    rng = np.random.default_rng(seed)
    data = bytearray(path.read_bytes())
    if seed % 3 == 0:  # a truncated tail
        data = data[: int(len(data) * rng.uniform(0.3, 0.99))]
    else:  # damaged ranges in the middle
        for _ in range(rng.integers(1, 4)):
            at = int(rng.integers(len(data) // 10, len(data) - 100))
            n = int(rng.integers(10, 4000))
            data[at:at + n] = rng.integers(0, 256, min(n, len(data) - at), dtype=np.uint8).tobytes()
    bad = tmp_path / "bad.avi"
    bad.write_bytes(bytes(data))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            t = load_video(bad, progress=False)
        except ValueError as e:
            assert "bad.avi" in str(e)
            return
        streamed = [int(n) for n, _, _ in iter_frames(bad)]
    names = list(t.names)
    assert names == sorted(set(names)) and all(0 <= i < 60 for i in names)
    skipped = {int(n) for n, _ in t.skipped}
    # Every frame is accounted for up to the container's count: decoded or skipped, said so.
    assert not skipped & set(names)
    assert streamed == names


@pytest.mark.parametrize("seed", SEEDS)
def test_trees_with_links(tmp_path, seed):
    rng = np.random.default_rng(seed)
    root = tmp_path / "t"
    dirs = [root]
    root.mkdir()
    images = []
    for i in range(12):
        d = dirs[int(rng.integers(len(dirs)))]
        if rng.random() < 0.4:
            sub = d / f"d{i}"
            sub.mkdir()
            dirs.append(sub)
        else:
            p = d / f"f{i}.png"
            cv2.imwrite(str(p), np.zeros((4, 4), np.uint8))
            images.append(p)
    for k in range(int(rng.integers(1, 4))):  # links to ancestors, siblings and themselves
        src = dirs[int(rng.integers(len(dirs)))]
        target = dirs[int(rng.integers(len(dirs)))]
        (src / f"link{k}").symlink_to(os.path.relpath(target, src), target_is_directory=True)
    if not images:
        return
    got = list_images(str(root / "**" / "*.png"))[0]
    assert sorted(got) == sorted(str(p) for p in images)  # each real image once


@pytest.mark.parametrize("seed", SEEDS[:4])
def test_file_names_of_arbitrary_bytes(tmp_path, seed):
    rng = np.random.default_rng(seed)
    route = make_demo(30, seed=seed)
    folders = []
    for side, frames in (("r", route.reference), ("q", route.query)):
        folder = os.fsencode(tmp_path / side)
        os.mkdir(folder)
        for i, f in enumerate(frames):
            junk = bytes(b for b in rng.integers(1, 256, 6, dtype=np.uint8) if b not in (0x2F, 0x2E))
            ok, buf = cv2.imencode(".png", f)
            with open(folder + b"/%03d" % i + junk + b".png", "wb") as fh:
                fh.write(buf.tobytes())
        folders.append(os.fsdecode(folder))
    out = tmp_path / "out"
    assert cli.main(["match", *folders, "--out", str(out), "-q"]) == 0
    from seqslam_rs.cli.output import read_matches_csv

    rows = read_matches_csv(out / "matches.csv")  # names with newlines are quoted
    assert len(rows) == 30
    names = sorted(os.listdir(os.fsencode(folders[1])))
    assert sorted(os.fsencode(r["name"]) for r in rows) == names  # (in natural order there)


KINDS = ["webp", "pgm", "text", "truncated png", "jpeg as bmp", "empty", "png header only"]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("seed", SEEDS[:3])
def test_files_that_are_not_what_their_extension_says(tmp_path, kind, seed):
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 256, (20, 24), dtype=np.uint8)
    png = cv2.imencode(".png", img)[1].tobytes()
    data = {
        "webp": cv2.imencode(".webp", img)[1].tobytes(),
        "pgm": cv2.imencode(".pgm", img)[1].tobytes(),
        "text": b"not an image at all\n" * int(rng.integers(1, 50)),
        "truncated png": png[: int(rng.integers(8, len(png) - 1))],
        "jpeg as bmp": cv2.imencode(".jpg", img)[1].tobytes(),
        "empty": b"",
        "png header only": png[:33],
    }[kind]
    path = tmp_path / ("x.bmp" if kind == "jpeg as bmp" else "x.png")
    path.write_bytes(data)
    try:
        out = read_image(path)
    except ValueError as e:
        assert path.name in str(e)
    else:
        assert out.shape[:2] == (20, 24)


def _interrupt_at(monkeypatch, module, names, k):
    """Raises KeyboardInterrupt (a SIGTERM's, in a command) at the k-th call of any of the
    os functions ``names`` made through ``module.os``; returns the list of calls."""
    calls = []
    for name in names:
        real = getattr(os, name)

        def wrapped(*a, _real=real, _name=name, **kw):
            calls.append(_name)
            if len(calls) - 1 == k:
                raise KeyboardInterrupt
            return _real(*a, **kw)

        monkeypatch.setattr(module.os, name, wrapped)
    return calls


@pytest.mark.parametrize("k", range(4))
@pytest.mark.parametrize("writer", ["map", "result", "output folder"])
def test_an_interruption_at_every_commit_step(tmp_path, monkeypatch, writer, k):
    import seqslam_rs.files as files_module

    rng = np.random.default_rng(k)
    frames = rng.integers(0, 256, (30, 16, 32), dtype=np.uint8)
    r_old, r_new = match(frames, frames, ds=4), match(frames[::-1].copy(), frames, ds=4)
    if writer == "map":
        target = tmp_path / "m.map"
        Map.from_frames(frames[:20]).save(target)

        def write():
            Map.from_frames(frames).save(target)

        def state():
            return len(Map.load(target))

        allowed = {20, 30}
    elif writer == "result":
        target = tmp_path / "r.npz"
        r_old.save(target)

        def write():
            r_new.save(target)

        def state():
            got = MatchResult.load(target)
            return "old" if got == r_old else "new" if got == r_new else "other"

        allowed = {"old", "new"}
    else:
        target = tmp_path / "out"
        target.mkdir()
        (target / "a.txt").write_text("old")
        tmp = files_module.fresh_dir(tmp_path, ".out.tmp-")
        (tmp / "b.txt").write_text("new")

        def write():
            files_module.replace_dir(tmp, target)

        def state():
            return tuple(sorted(p.name for p in Path(target).iterdir()))

        allowed = {("a.txt",), ("b.txt",)}
    calls = _interrupt_at(monkeypatch, files_module, ["replace", "link", "rename", "unlink"], k)
    try:
        write()
    except KeyboardInterrupt:
        pass
    monkeypatch.undo()
    assert state() in allowed, (writer, k, calls)
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(".tmp-")]
    assert not leftovers, leftovers
