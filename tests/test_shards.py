"""Checkpoint shards as data: read only as the plan expects, every crafted folder one line in seconds, a
pickle never loaded, and nothing deleted that granwarp did not make."""

import errno
import hashlib
import io
import json
import os
import pickle
import resource
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

import granwarp as gw
import granwarp.engine.checkpoints as checkpoints
import granwarp.engine.ensemble as dist
from granwarp.core.errors import GranwarpError

from conftest import assert_same_summary

ROOT = Path(__file__).resolve().parents[1]
SCENE = (
    'name = "ck"\nrows = 30\nruns = 4\nseed = 3\n[observables]\nnetwork_piles = 1\nforce_distribution = true\n'
    "stress = true\nwindow = 5\nchains = true\nfabric = true\ndepths = [15, 30]\n"
)
FIRST = "piles-00000000-00000002.shard"


def _run(tmp_path, **over):
    s = gw.parse_scene(SCENE).with_overrides(**over)
    folder = tmp_path / "out" / "ck.shards" / "local"
    res, ck, _ = dist.run_checkpointed(s, folder=folder, shard_piles=2, log=lambda m: None)
    return s, folder, ck, res


def _again(s, folder):
    return dist.run_checkpointed(s, folder=folder, shard_piles=2, log=lambda m: None)


def _cli(tmp_path, timeout=120, runs=4):
    """`granwarp simulate --checkpoint` of SCENE into tmp_path/out, under an 8 GiB address-space limit."""
    scene = tmp_path / "ck.toml"
    scene.write_text(SCENE.replace("runs = 4", f"runs = {runs}"))
    limit = lambda: resource.setrlimit(resource.RLIMIT_AS, (8 << 30, 8 << 30))  # noqa: E731
    t0 = time.perf_counter()
    p = subprocess.run(
        [sys.executable, "-m", "granwarp.cli.main", "simulate", str(scene), "--out", str(tmp_path / "out")]
        + ["--checkpoint", "--shard-piles", "2", "-q"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=timeout,
        preexec_fn=limit,
    )
    return p, time.perf_counter() - t0


def _members(path: Path) -> tuple[dict, bytes]:
    raw = path.read_bytes()
    head, _, data = raw.partition(b"\n")
    with zipfile.ZipFile(io.BytesIO(data)) as z:
        return {n: z.read(n) for n in z.namelist()}, head


def _write(path: Path, members: dict, key: str, shard) -> None:
    """A shard with these members and a first line recomputed for them (what anyone can compute)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    data = buf.getvalue()
    meta = {"format": checkpoints.ACCUMULATOR_FORMAT, "fingerprint": key, "shard": shard, "bytes": len(data)}
    meta["sha256"] = checkpoints._digest(key, shard, data)
    path.write_bytes(b"granwarp-shard " + json.dumps(meta).encode() + b"\n" + data)


def _npy(a: np.ndarray) -> bytes:
    f = io.BytesIO()
    np.lib.format.write_array(f, a, allow_pickle=True)
    return f.getvalue()


def _npy_header(descr, shape, data: bytes = b"") -> bytes:
    f = io.BytesIO()
    np.lib.format.write_array_header_1_0(f, {"descr": descr, "fortran_order": False, "shape": shape})
    return f.getvalue() + data


# ---- arrays that are not what the plan expects -----------------------------------------------------

INTS = "obs.widths.w.S1.ints.npy"  # (rows,) int64


def _structured(m):
    m[INTS] = _npy_header([("a", "|O"), ("b", "<i8")], (30,), b"\0" * 16 * 30)


def _object(m):
    m[INTS] = _npy(np.array([object()] * 30, dtype=object))


def _float32(m):
    m[INTS] = _npy(np.zeros(30, dtype=np.float32))


def _longer(m):
    m[INTS] = _npy(np.zeros(31, dtype=np.int64))


def _huge(m):
    m[INTS] = _npy_header("<i8", (10**15,))  # its header alone: nothing may be allocated for it


def _uncarried(m):
    limbs = np.lib.format.read_array(io.BytesIO(m["obs.floor.fy.S1.limbs.npy"]))  # V: floats, many limbs
    assert limbs.shape[-1] > 1
    limbs[..., 0] = -5
    m["obs.floor.fy.S1.limbs.npy"] = _npy(limbs)


def _spans(m):
    count = np.lib.format.read_array(io.BytesIO(m["obs.floor.v_count.npy"]))
    m["obs.floor.v_count.npy"] = _npy(np.append(count, 0))  # one bin more than its sums have


def _extra(m):
    m["payload.npy"] = _npy(np.zeros(3))


def _missing(m):
    del m["net.0.k.npy"]


def _pid(m):
    v = json.loads(m["values.json"])
    v["n_piles"] = 10**9
    m["values.json"] = json.dumps(v).encode()


def _device(m):
    v = json.loads(m["values.json"])
    v["device"] = ["cpu"]
    m["values.json"] = json.dumps(v).encode()


@pytest.mark.parametrize(
    "change, says",
    [
        (_structured, r"obs\.widths\.w\.S1\.ints: dtype \[\('a', 'O'\), \('b', '<i8'\)\], not int64"),
        (_object, r"obs\.widths\.w\.S1\.ints: dtype object, not int64"),
        (_float32, r"obs\.widths\.w\.S1\.ints: dtype float32, not int64"),
        (_longer, r"obs\.widths\.w\.S1\.ints: shape \(31,\), not 30"),
        (_huge, r"obs\.widths\.w\.S1\.ints: shape \(1000000000000000,\), not 30"),
        (_uncarried, r"obs\.floor\.fy\.S1: its limbs are not carried"),
        (_spans, r"the spans of obs\.floor disagree"),
        (_extra, r"it holds payload\.npy, which no shard of this run has"),
        (_missing, r"it has no array net\.0\.k"),
        (_pid, r"its n_piles = 1000000000 is not an integer in 2 \.\. 2"),
        (_device, r"its device is not a printable string"),
    ],
)
def test_a_shard_holds_only_the_arrays_and_values_the_plan_expects(tmp_path, change, says):
    s, folder, ck, _ = _run(tmp_path)
    members, _ = _members(folder / FIRST)
    change(members)
    _write(folder / FIRST, members, ck.key, [0, 2])
    t0 = time.perf_counter()
    with pytest.raises(GranwarpError, match=rf"{FIRST}: not a shard of this run: {says}.*; remove it"):
        _again(s, folder)
    assert time.perf_counter() - t0 < 20


def test_an_object_array_in_a_shard_is_refused_by_the_command_in_one_line(tmp_path):
    s, folder, ck, _ = _run(tmp_path)
    members, _ = _members(folder / FIRST)
    _object(members)
    _write(folder / FIRST, members, ck.key, [0, 2])
    p, _ = _cli(tmp_path)
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert f"{FIRST}: not a shard of this run: obs.widths.w.S1.ints: dtype object" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr, p.stderr


# ---- a pickle with a forged pointer ------------------------------------------------------------------


class _ForgedDtype:
    """dtype('O') with its flags forged to 0: NumPy then takes an element's 8 raw bytes as a pointer."""

    def __reduce__(self):
        return np.dtype, ("O8", False, True), (3, "|", None, None, None, -1, -1, 0)


class _ForgedArray:
    def __reduce__(self):
        core = getattr(np, "_core", None) or np.core

        return core.multiarray._reconstruct, (np.ndarray, (0,), b"b"), (1, (1,), _ForgedDtype(), False, b"\x41" * 8)


def test_a_pickled_shard_with_a_forged_object_array_is_refused_not_loaded(tmp_path):
    """Only the classes the older restricted unpickler admitted: loading it crashed the process (exit 139)."""
    s, folder, ck, _ = _run(tmp_path)
    res = gw.simulate(s.with_overrides(runs=2))
    res.device = _ForgedArray()
    data = pickle.dumps(res, protocol=pickle.HIGHEST_PROTOCOL)
    key = json.loads((folder / "fingerprint.json").read_text())["fingerprint"]
    meta = {"fingerprint": key, "shard": [0, 2], "bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
    for p in folder.glob("piles-*"):
        p.unlink()
    (folder / "piles-00000000-00000002.pkl").write_bytes(b"granwarp-shard " + json.dumps(meta).encode() + b"\n" + data)
    p, _ = _cli(tmp_path)
    assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
    assert "piles-00000000-00000002.pkl: a pickled shard of an older granwarp, not read" in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr, p.stderr


# ---- crafted folders: one line naming the file, in seconds ---------------------------------------------


@pytest.mark.parametrize(
    "name", ["piles-4-4.pkl", "piles-4-4.shard", "piles-00000004-00000004.shard", "piles-00000002-00000002.pkl"]
)
def test_an_empty_shard_with_a_crafted_name_is_one_line_in_seconds(tmp_path, name):
    """Piles 4..3 (or 2..1) as a finished shard made the shard list grow without end."""
    _run(tmp_path)
    (tmp_path / "out" / "ck.shards" / "local" / name).write_bytes(b"")
    p, seconds = _cli(tmp_path, timeout=90, runs=8)
    assert p.returncode == 2 and name in p.stderr, (p.returncode, p.stderr[-2000:])
    assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr, p.stderr
    assert seconds < 60


def _plant(folder: Path, case: str, other: Path) -> None:
    first = folder / FIRST
    if case == "folder":
        first.unlink()
        first.mkdir()
    elif case == "symlink":  # to a copy of the shard itself: a link is refused whatever it points to
        first.rename(folder.parent / "elsewhere")
        first.symlink_to(folder.parent / "elsewhere")
    elif case == "huge numbers":
        (folder / ("piles-" + "9" * 30 + "-" + "9" * 31 + ".shard")).write_bytes(b"")
    elif case == "more piles than a shard":
        (folder / "piles-00000000-00000003.shard").write_bytes(first.read_bytes())
    elif case == "beyond 2**31":
        (folder / "piles-2147483647-2147483648.shard").write_bytes(b"")
    elif case == "overlapping":
        (folder / "piles-00000001-00000003.shard").write_bytes(first.read_bytes())
    elif case == "sparse 1 TB":
        first.unlink()
        with open(first, "wb") as f:
            f.truncate(10**12)
    elif case == "claims 1 TB":
        head = first.read_bytes().partition(b"\n")[0]
        meta = json.loads(head[len(b"granwarp-shard ") :])
        meta["bytes"] = 10**12
        with open(first, "wb") as f:
            f.write(b"granwarp-shard " + json.dumps(meta).encode() + b"\n")
            f.truncate(10**12)
    elif case == "claims Infinity bytes":
        first.write_bytes(b'granwarp-shard {"bytes": Infinity, "sha256": "x"}\n')
    elif case == "another seed's":
        first.write_bytes((other / FIRST).read_bytes())
    elif case == "another seed's, its fingerprint edited":
        head, _, data = (other / FIRST).read_bytes().partition(b"\n")
        meta = json.loads(head[len(b"granwarp-shard ") :])
        meta["fingerprint"] = json.loads((folder / "fingerprint.json").read_text())["fingerprint"]
        first.write_bytes(b"granwarp-shard " + json.dumps(meta).encode() + b"\n" + data)
    elif case == "fingerprint a folder":
        (folder / "fingerprint.json").unlink()
        (folder / "fingerprint.json").mkdir()
    elif case == "fingerprint a link":
        (folder / "fingerprint.json").rename(folder.parent / "elsewhere.json")
        (folder / "fingerprint.json").symlink_to(folder.parent / "elsewhere.json")


@pytest.mark.parametrize(
    "case, says",
    [
        ("folder", f"{FIRST}: a folder, not a shard granwarp wrote"),
        ("symlink", f"{FIRST}: a symbolic link, not a shard granwarp wrote"),
        ("huge numbers", "piles-999999999999999999999999999999-99999999999999999999999999999"),
        ("more piles than a shard", "piles-00000000-00000003.shard: not a shard granwarp writes here"),
        ("beyond 2**31", "piles-2147483647-2147483648.shard: not a shard granwarp writes here"),
        ("overlapping", "piles-00000001-00000003.shard: its piles overlap those of piles-00000000-00000002.shard"),
        ("sparse 1 TB", f"{FIRST}: not a granwarp shard"),
        ("claims 1 TB", f"{FIRST}: its first line says 1000000000000 bytes, more than a shard of this run holds"),
        ("claims Infinity bytes", f"{FIRST}: its first line is damaged"),
        ("another seed's", f"{FIRST}: a shard of another run"),
        ("another seed's, its fingerprint edited", f"{FIRST}: its contents do not match the checksum"),
        ("fingerprint a folder", "fingerprint.json: a folder, not a granwarp checkpoint fingerprint"),
        ("fingerprint a link", "fingerprint.json: a symbolic link, not a granwarp checkpoint fingerprint"),
    ],
)
def test_a_crafted_checkpoint_folder_is_refused_by_name_in_seconds(tmp_path, case, says):
    s, folder, _, _ = _run(tmp_path)
    _, other, _, _ = _run(tmp_path / "other", seed=99)
    _plant(folder, case, other)
    t0 = time.perf_counter()
    with pytest.raises(GranwarpError) as e:
        _again(s, folder)
    assert says in str(e.value) and len(str(e.value).splitlines()) == 1, str(e.value)
    assert time.perf_counter() - t0 < 20


def test_a_link_at_the_scene_shards_folder_is_refused_and_nothing_is_made_through_it(tmp_path):
    s = gw.parse_scene(SCENE)
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "ck.shards").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(GranwarpError) as e:
        _again(s, tmp_path / "out" / "ck.shards" / "local")
    assert f"{tmp_path / 'out' / 'ck.shards'}: a symbolic link" in str(e.value), str(e.value)
    assert list((tmp_path / "elsewhere").iterdir()) == []


def test_only_this_users_temporaries_of_a_gone_process_are_removed(tmp_path, monkeypatch):
    """The checkpoint folder's temporaries follow core.files' rule: a plain file of this user, a pid a
    process can have (<= 2**22) that is gone."""
    s, folder, _, _ = _run(tmp_path)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    pid = int(dead.stdout)
    mine, huge = folder / f".{FIRST}.{pid}.a.tmp", folder / f".{FIRST}.{1 << 30}.b.tmp"
    for p in (mine, huge):
        p.write_bytes(b"x")
    checkpoints._remove_stale_temps(folder)
    assert not mine.exists() and huge.exists()
    theirs = folder / f".{FIRST}.{pid}.c.tmp"
    theirs.write_bytes(b"x")
    uid = os.lstat(theirs).st_uid
    monkeypatch.setattr(os, "geteuid", lambda: uid + 1)
    checkpoints._remove_stale_temps(folder)
    assert theirs.exists()


@pytest.mark.parametrize("cut", [0, 10, 100, -100])
def test_a_truncated_shard_is_solved_again_with_a_warning(tmp_path, cut):
    s, folder, _, first = _run(tmp_path)
    raw = (folder / FIRST).read_bytes()
    (folder / FIRST).write_bytes(raw[:cut])
    warned = []
    again, _, loaded = dist.run_checkpointed(s, folder=folder, shard_piles=2, log=lambda m: None, warn=warned.append)
    assert loaded == 1 and warned == [f"{folder / FIRST}: truncated ({len(raw[:cut])} bytes); solving that shard again"]
    assert_same_summary(again, first)
    assert _again(s, folder)[2] == 2  # saved again, whole


# ---- what a shard saves ---------------------------------------------------------------------------


def _same(a, b) -> bool:
    if hasattr(a, "__dict__") or hasattr(a, "__slots__"):
        return type(a) is type(b) and all(_same(getattr(a, k), getattr(b, k)) for k in _fields(a))
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
    return type(a) is type(b) and (a == b or a != a and b != b)


def _fields(obj):
    return obj.__slots__ if hasattr(obj, "__slots__") else vars(obj)


LAYER = (
    'name = "lay"\ngeometry = "layer"\nrows = 20\nruns = 4\n[layer]\nwidth = 20\n[run]\nprecision = "float32"\n'
    "[observables]\nnetwork_piles = 1\nstress = true\nwindow = 5\nforce_distribution = true\ndepths = [10, 20]\n"
)


@pytest.mark.parametrize("kind", ["pile", "response", "float32 layer"])
def test_every_accumulator_saves_all_it_accumulates_and_reads_back_the_same(tmp_path, kind):
    """A field an accumulator changes as piles come but does not name in state_fields would be lost in
    a checkpoint: every other field must be the fresh accumulator's (a parameter of the scene)."""
    from granwarp.engine.shard_data import decode, encode
    from granwarp.workflows.response import ResponseHook

    response = kind == "response"
    text = {"pile": SCENE, "float32 layer": LAYER}.get(kind) or SCENE.replace("network_piles = 1", "network_piles = 0")
    s = gw.parse_scene(text + ("[response]\nforces = [0.1, 1.0]\ndepth = 5\n" if response else ""))
    hook = ResponseHook(s) if response else dist.PLAIN
    res = dist.run_ensemble(s, piles=range(2), networks=[] if response else [0], hook=hook)
    plan = hook.plan(s, s.plan())
    fresh = dist.accumulators(s, plan)
    assert ("response" in fresh) == response and len(fresh) >= {"pile": 7, "response": 2}.get(kind, 4)
    for name, acc in res.observables.items():
        for f, v in vars(acc).items():
            if f not in type(acc).state_fields:
                assert _same(v, getattr(fresh[name], f)), f"{name}.{f} changes but is not in state_fields"
    want = dist.shard_expected(s, plan, 0, 2, copies=hook.copies)
    back = decode(encode(res), want)
    for name, acc in res.observables.items():
        assert _same(back.observables[name], acc), name
    assert sorted(back.networks) == sorted(res.networks) == ([] if response else [0])
    assert all(_same(a, b) for p in res.networks for a, b in zip(back.networks[p], res.networks[p]))
    assert (back.n_piles, back.sites, back.device) == (res.n_piles, res.sites, res.device)


# ---- nothing deleted that granwarp did not make ------------------------------------------------------


def _full_disk(*args, **kw):
    raise OSError(errno.ENOSPC, "No space left on device")


@pytest.mark.parametrize("user_file", [False, True])
def test_a_full_disk_removes_only_the_folders_granwarp_made_and_its_own_files(tmp_path, monkeypatch, user_file):
    s = gw.parse_scene(SCENE)
    out = tmp_path / "out"
    folder = out / "ck.shards" / "local"
    if user_file:
        folder.mkdir(parents=True)
        (folder / "notes.txt").write_text("mine")
    else:
        out.mkdir()
    monkeypatch.setattr(checkpoints, "_save", _full_disk)
    with pytest.raises(GranwarpError, match="No space left on device") as e:
        dist.run_checkpointed(s, folder=folder, shard_piles=2, log=lambda m: None)
    if user_file:
        assert (folder / "notes.txt").read_text() == "mine"
        assert sorted(os.listdir(folder)) == ["notes.txt"]
        assert f"kept {folder}: it holds what granwarp did not make (notes.txt)" in str(e.value)
    else:
        assert os.listdir(out) == []  # the folders it made, gone
