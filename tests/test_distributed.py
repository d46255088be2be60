"""seqslam_rs.distributed on a real Dask cluster of worker processes: the same bits as
seqslam_rs.match for every input kind, preset and sharding; a worker killed mid-run gives
the same bits after Dask's retry; a scheduler that is unreachable or disappears, or a task
whose worker died too often, is a clear error."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

distributed = pytest.importorskip("distributed", reason="needs the extra seqslam_rs[distributed]")
da = pytest.importorskip("dask.array")

from conftest import DATASETS  # noqa: E402

import seqslam_rs as s  # noqa: E402
from seqslam_rs import cli  # noqa: E402
from seqslam_rs import distributed as sd  # noqa: E402
from seqslam_rs.camera import Preprocess  # noqa: E402
from seqslam_rs.errors import PerformanceWarning  # noqa: E402
from seqslam_rs.io import load_video  # noqa: E402

FIELDS = ("reference_index", "velocity", "score", "ratio", "matched")


def assert_same_bits(a: s.MatchResult, b: s.MatchResult) -> None:
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert x.dtype == y.dtype and x.shape == y.shape, f
        np.testing.assert_array_equal(x.view(np.uint8), y.view(np.uint8), err_msg=f)


def _cluster(n: int = 2):
    return distributed.LocalCluster(
        n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0"
    )


@pytest.fixture(scope="module")
def client():
    with _cluster() as cl, distributed.Client(cl) as c:
        yield c


def _route(n: int, m: int, seed: int, shape=(32, 64)):
    rng = np.random.default_rng(seed)
    ref = rng.integers(0, 256, (n, *shape), dtype=np.uint8)
    # The query revisits the reference with noise, so there are real matches to find.
    idx = np.clip(np.arange(m) + 13, 0, n - 1)
    noise = rng.integers(-40, 41, (m, *shape))
    qry = np.clip(ref[idx].astype(int) + noise, 0, 255).astype(np.uint8)
    return ref, qry


@pytest.mark.parametrize("preset, extra", [
    ("paper", {}), ("paper", {"window": "centred", "ds": 7}), ("paper", {"template_dtype": "float32"}),
    ("openseqslam", {}), ("openseqslam", {"r_exclude": 30}),
    ("robust", {}), ("robust", {"q_window": 5, "ds": 6, "ds_min": 2}),
])  # fmt: skip
@pytest.mark.parametrize("shards, block", [(1, None), (1, 23), (3, 41), (5, 9)])
def test_equal_to_match_on_random_routes(client, preset, extra, shards, block):
    ref, qry = _route(230, 170, seed=len(extra) + shards)
    want = s.match(ref, qry, preset, **extra)
    got = sd.match(ref, qry, preset, client=client, shards=shards, block=block, progress=False, **extra)
    assert_same_bits(got, want)
    assert (want.reference_index >= 0).sum() > 100


def test_equal_to_match_on_nordland(client, nordland):
    summer, winter = nordland
    ref, qry = summer[:2000], winter[:1500]
    for preset in ("paper", "openseqslam", "robust"):
        want = s.match(ref, qry, preset)
        for shards in (1, 2):
            got = sd.match(ref, qry, preset, client=client, shards=shards, max_memory="8MiB", progress=False)
            assert_same_bits(got, want)


def test_dask_array_and_traverse_inputs(client):
    ref, qry = _route(150, 120, seed=9)
    want = s.match(ref, qry)
    dref, dqry = da.from_array(ref, chunks=50), da.from_array(qry, chunks=33)
    got = sd.match(dref, dqry, client=client, progress=False)
    assert_same_bits(got, want)
    with pytest.raises(TypeError, match="query: expected a 3-D uint8 dask array"):
        sd.match(ref, da.from_array(qry.astype(np.float32)), client=client, progress=False)


def _write_folder(folder: Path, frames: np.ndarray) -> Path:
    folder.mkdir()
    for i, f in enumerate(frames):
        assert cv2.imwrite(str(folder / f"f{i:04d}.png"), f)
    return folder


def test_workers_read_query_folders_and_videos(client, tmp_path):
    ref, qry = _route(120, 90, seed=11)
    folder = _write_folder(tmp_path / "q", qry)
    want = s.match(ref, str(folder))  # loaded on the client with the default preprocess
    got = sd.match(ref, str(folder), client=client, block=20, progress=False)
    assert_same_bits(got, want)
    video = tmp_path / "q.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 32))
    for f in qry:
        writer.write(cv2.cvtColor(f, cv2.COLOR_GRAY2BGR))
    writer.release()
    assert_same_bits(sd.match(ref, str(video), client=client, block=25, progress=False),
                     s.match(ref, str(video)))


def test_a_real_video_query_decoded_by_the_workers_equals_match(client):
    # H.264 with sparse keyframes; tasks of 16 queries seek to their first frame (checked
    # by its time) instead of decoding from frame 0 each.
    clip = DATASETS / "dashcam-solidwhiteright" / "solidWhiteRight.mp4"
    if not clip.is_file():
        pytest.skip(f"real dataset not available: {clip} is absent (../shared/datasets)")
    ref = load_video(clip, fps=5, progress=False).frames  # a map at 5 frames/s
    want = s.match(ref, str(clip))
    got = sd.match(ref, str(clip), client=client, block=16, progress=False)
    assert got == want
    assert_same_bits(got, want)


def test_a_bad_file_read_by_a_worker_is_named(client, tmp_path):
    ref, qry = _route(120, 90, seed=12)
    folder = _write_folder(tmp_path / "q", qry)
    bad = folder / "f0050.png"
    bad.write_bytes(b"not a png")
    with pytest.raises(ValueError, match="f0050.png"):
        sd.match(ref, str(folder), client=client, block=20, progress=False)
    # A crop that does not fit one smaller image: the error names that file.
    cv2.imwrite(str(bad), qry[50][:16, :32])
    with pytest.raises(ValueError, match="f0050.png"):
        sd.match(ref, str(folder), client=client, block=20, progress=False,
                 preprocess=Preprocess(size=(64, 32), crop=(0, 0, 60, 30)))
    with pytest.raises(ValueError, match="query: frames of 64x48 .* do not match the reference's 64x32"):
        sd.match(ref, str(folder), client=client, progress=False, preprocess=Preprocess(size=(64, 48)))
    with pytest.raises(ValueError, match=r"query: expected frames of the reference's size 32x64"):
        sd.match(ref, qry[:, :16], client=client, progress=False)


def test_shards_need_only_their_own_working_set(client):
    ref, qry = _route(2000, 300, seed=18)
    budget = 60_000  # below the whole map's minimum, above one shard's
    with pytest.raises(ValueError, match="max_memory: expected at least"):
        sd.match(ref, qry, client=client, max_memory=budget, progress=False)
    got = sd.match(ref, qry, client=client, shards=8, max_memory=budget, progress=False)
    assert_same_bits(got, s.match(ref, qry))


def test_a_missing_file_is_the_workers_error_not_a_lost_scheduler(client, tmp_path):
    ref, qry = _route(120, 90, seed=19)
    folder = _write_folder(tmp_path / "q", qry)
    src = sd._query_source(str(folder), Preprocess())
    (folder / "f0040.png").unlink()
    # Listed on the client, gone when a worker reads it (a worker without the client's disk).
    futures: list = []
    with pytest.raises(FileNotFoundError, match="f0040.png"):
        sd._run(distributed, client, s.Params(), s.patch_normalise(ref), src, 120, 90, [(0, 120)],
                [_core_layout(120, 90)], [(0, 45), (45, 90)], 1 << 30, False, futures)
    assert futures


def _core_layout(n, m):
    from seqslam_rs import _core

    return _core.job_layout(s.Params().compiled, n, m, (0, m, 0, n, 1 << 30), 1)


def test_bad_arguments_are_named(client):
    ref, qry = _route(100, 60, seed=13)
    for kw, name in (({"shards": 0}, "shards"), ({"shards": 101}, "shards"), ({"block": 0}, "block"),
                     ({"max_memory": 100}, "max_memory"), ({"max_memory": "lots"}, "max_memory")):
        with pytest.raises(ValueError, match=name):
            sd.match(ref, qry, client=client, progress=False, **kw)
    with pytest.raises(TypeError, match="client"):
        sd.match(ref, qry, client=42, progress=False)
    with pytest.raises(ValueError, match="workers"):
        sd.match(ref, qry, workers=0, progress=False)


def test_progress_is_off_by_default_as_in_match(client, capsys):
    ref, qry = _route(80, 60, seed=15)
    want = s.match(ref, qry)
    assert_same_bits(sd.match(ref, qry, client=client), want)
    assert capsys.readouterr().err == ""
    assert_same_bits(sd.match(ref, qry, client=client, progress=True), want)
    err = capsys.readouterr().err
    assert "matching on Dask" in err and "Dask dashboard: " in err


SCRIPT = """
import numpy as np
from seqslam_rs import distributed

def run():
    ref = np.random.default_rng(0).integers(0, 256, (60, 16, 32), dtype=np.uint8)
    print("matched", len(distributed.match(ref, ref, ds=5, workers=1, progress=False)))
"""


@pytest.mark.parametrize("guarded", [False, True])
def test_a_script_without_the_main_guard_is_told_to_add_it(tmp_path, guarded):
    # Issue 24, section 6: each spawned worker of the local cluster re-imports the script.
    script = tmp_path / "script.py"
    call = 'if __name__ == "__main__":\n    run()\n' if guarded else "run()\n"
    script.write_text(textwrap.dedent(SCRIPT) + call)
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    if guarded:
        assert done.returncode == 0, done.stderr
        assert done.stdout.split() == ["matched", "60"]
        return
    assert done.returncode != 0 and "matched" not in done.stdout
    advice = 'put the call under `if __name__ == "__main__":`'
    # The parent's error, and the worker's own, which names the script it was re-importing.
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("RuntimeError: workers: the local cluster's worker processes failed "
                           "to start") and advice in last
    assert (f"RuntimeError: distributed.match: called while a spawned worker re-imports the "
            f"script {script}; {advice}") in done.stderr


def test_an_unreachable_scheduler_is_a_clear_error_within_the_timeout():
    ref, qry = _route(60, 40, seed=14)
    t = time.monotonic()
    with pytest.raises(ConnectionError, match=r"scheduler: .*tcp://127.0.0.1:9 .*within 2 s"):
        sd.match(ref, qry, client="tcp://127.0.0.1:9", timeout=2, progress=False)
    assert time.monotonic() - t < 30


@pytest.mark.parametrize("banner", [None, b"SSH-2.0-OpenSSH_9.2\r\n" * 4])
def test_a_service_that_is_not_dask_is_a_connection_error_within_the_timeout(banner):
    # Issue 23, item 14: a silent service hung past 100 s with --connect-timeout 5; one that
    # sends a banner gave "MemoryError: Unable to allocate 2.82 EiB".
    import socket

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    port = server.getsockname()[1]
    held = []

    def serve():
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            held.append(conn)
            if banner:
                conn.sendall(banner)

    threading.Thread(target=serve, daemon=True).start()
    ref, qry = _route(60, 40, seed=14)
    t = time.monotonic()
    try:
        with pytest.raises(ConnectionError, match=rf"scheduler: .*tcp://127.0.0.1:{port}"):
            sd.match(ref, qry, client=f"tcp://127.0.0.1:{port}", timeout=2, progress=False)
    finally:
        server.close()
        for c in held:
            c.close()
    assert time.monotonic() - t < 10
    for bad in (float("nan"), 0, -1.0, "5"):
        with pytest.raises(ValueError, match="timeout"):
            sd.match(ref, qry, client="tcp://127.0.0.1:9", timeout=bad, progress=False)


def _run_in_thread(fn):
    box: dict = {}

    def target():
        try:
            box["result"] = fn()
        except BaseException as e:  # noqa: BLE001 - handed to the test
            box["error"] = e

    th = threading.Thread(target=target)
    th.start()
    return th, box


def _wait_processing(c, timeout=60.0):
    """The address of a worker with a task running, once the run has started."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        busy = [w for w, tasks in c.processing().items() if tasks]
        if busy:
            return busy[0]
        time.sleep(0.005)
    raise AssertionError("no task started")


def test_a_worker_killed_mid_run_is_retried_to_the_same_bits():
    # Tasks are pure and retried (sd.RETRIES) when their worker dies: killing a busy worker
    # once must give exactly the undisturbed run's result, not an error.
    ref, qry = _route(6000, 1200, seed=15)
    with _cluster() as cl, distributed.Client(cl) as c:
        want = sd.match(ref, qry, client=c, block=60, progress=False)
        pids = c.run(os.getpid)
        th, box = _run_in_thread(lambda: sd.match(ref, qry, client=c, block=60, progress=False))
        victim = _wait_processing(c)
        assert th.is_alive()
        os.kill(pids[victim], signal.SIGKILL)
        th.join(300)
        assert pids[victim] not in c.run(os.getpid).values()  # the run lost that worker
    assert not th.is_alive()
    assert "error" not in box, repr(box.get("error"))
    assert box["result"] == want
    assert_same_bits(box["result"], want)
    assert_same_bits(want, s.match(ref, qry))


def test_a_task_whose_worker_died_too_often_is_a_clear_error(client, monkeypatch):
    ref, qry = _route(60, 40, seed=6)

    def killed(*args, **kwargs):
        worker = type("Worker", (), {"address": "tcp://127.0.0.1:1"})()
        raise distributed.KilledWorker("key", worker, sd.RETRIES)

    monkeypatch.setattr(sd, "_run", killed)
    with pytest.raises(RuntimeError, match=rf"a task failed {sd.RETRIES + 1} times because its worker died"):
        sd.match(ref, qry, client=client, progress=False)


def test_a_scheduler_that_disappears_mid_run_is_a_clear_error():
    ref, qry = _route(6000, 1200, seed=16)
    cl = _cluster()
    c = distributed.Client(cl)
    try:
        th, box = _run_in_thread(lambda: sd.match(ref, qry, client=c, block=60, progress=False))
        _wait_processing(c)
        cl.close()
        th.join(120)
    finally:
        c.close()
    assert not th.is_alive()
    assert "result" not in box
    assert isinstance(box["error"], ConnectionError), repr(box["error"])
    assert "scheduler" in str(box["error"])


def test_cli_workers_equal_a_local_run_and_unreachable_scheduler_writes_nothing(tmp_path):
    ref, qry = _route(150, 100, seed=17)
    rf, qf = _write_folder(tmp_path / "r", ref), _write_folder(tmp_path / "q", qry)
    assert cli.main(["match", str(rf), str(qf), "--out", str(tmp_path / "local"), "-q"]) == 0
    assert cli.main(["match", str(rf), str(qf), "--out", str(tmp_path / "dask"), "-q",
                     "--workers", "2", "--max-memory", "16MiB"]) == 0
    local, dask = (tmp_path / d / "matches.csv" for d in ("local", "dask"))
    assert local.read_bytes() == dask.read_bytes()
    out = tmp_path / "never"
    assert cli.main(["match", str(rf), str(qf), "--out", str(out), "-q",
                     "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "2"]) == 1
    assert not out.exists()
    assert cli.main(["match", str(rf), str(qf), "--out", str(out), "-q",
                     "--workers", "2", "--keep-matrices"]) == 2
    assert cli.main(["match", str(rf), str(qf), "--out", str(out), "-q", "--max-memory", "x"]) == 2
    for bad in ("-1", "nan", "soon"):
        assert cli.main(["match", str(rf), str(qf), "--out", str(out), "-q",
                         "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", bad]) == 2
    assert not out.exists()


@pytest.mark.parametrize("block", [None, 23])
def test_candidate_search_equal_to_match(client, block):
    ref, qry = _route(230, 170, seed=11)
    want = s.match(ref, qry, candidates=6)
    # 230 references: the exhaustive search would be faster, which it says.
    with pytest.warns(PerformanceWarning, match="candidates=6: on 230 references"):
        got = sd.match(ref, qry, client=client, block=block, progress=False, candidates=6)
    assert_same_bits(got, want)
    assert got.approximate
    with pytest.raises(ValueError, match="shards"):
        sd.match(ref, qry, client=client, shards=2, progress=False, candidates=6)


def test_input_errors_of_a_task_are_returned_not_retried():
    # Issue 23 (smaller): a task failing on a bad file was retried 3 times; a deterministic
    # input error is now returned by the task (Dask retries only raised errors) and raised
    # by the client.
    ref, qry = _route(60, 40, seed=3)
    p = s.Params()
    rt = s.make_templates(ref, p)
    bad = qry[:, :16]  # frames of another size: templates of the wrong length
    out = sd._task("run", rt, 0, 60, bad, (0, 40), 40, p, (0, 40, 0, 60), None, 1 << 26)
    assert isinstance(out, sd._InputError) and type(out.error) is ValueError
    with pytest.raises(ValueError, match="query: expected templates of the reference's 2048 values"):
        out.raise_it()


def test_a_run_cancelled_because_every_worker_was_lost_says_so(client, monkeypatch):
    # Issue 23 (smaller): losing every worker was reported only as "the run was cancelled".
    ref, qry = _route(60, 40, seed=5)

    def cancelled(*args, **kwargs):
        raise distributed.client.FutureCancelledError("key", reason="lost")

    monkeypatch.setattr(sd, "_run", cancelled)
    monkeypatch.setattr(client, "scheduler_info", lambda **kw: {"workers": {}})
    with pytest.raises(ConnectionError, match="every worker was lost, and the copies of the map"):
        sd.match(ref, qry, client=client, progress=False)
    monkeypatch.setattr(client, "scheduler_info", lambda **kw: {"workers": {"w": {}}})
    with pytest.raises(ConnectionError, match=r"the run was cancelled \("):
        sd.match(ref, qry, client=client, progress=False)
