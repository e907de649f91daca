"""Model files: atomic saves, a checksum, and loads that refuse every damaged or foreign file with a
typed error (issue 10, items 2, 3, 9)."""

from __future__ import annotations

import json
import os
import signal
import time
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hioc
from hioc import _io
from hioc._io import FORMAT_VERSION, load_model, save_model
from hioc.errors import HiocError, InvalidParameterError, ModelFileError

KIND = "hioc.MaxEntIOC"


@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(0)
    feats = rng.uniform(0.2, 1.0, (5, 5, 3))
    feats[..., 0] = 1.0
    graph = hioc.Graph.from_grid((5, 5), feats, connectivity=4)
    paths = hioc.sample_paths(graph, graph.edge_costs(np.array([2.0, 1.0, 1.0])), 0, 24, 8, rng)
    demos = [hioc.Demonstration(graph, p) for p in paths]
    return hioc.MaxEntIOC(progress=False, max_iter=20, l2=0.01).fit(demos), demos


@pytest.fixture
def saved(fitted, tmp_path):
    model, _ = fitted
    path = model.save(tmp_path / "model")
    header, arrays = load_model(path, KIND)
    return path, header, arrays


def _big_model(seed: int, d: int) -> hioc.MaxEntIOC:
    """A 'fitted' model with d weights (8 d bytes): the state save writes, without a fit."""
    model = hioc.MaxEntIOC(progress=False)
    model.weights_ = np.random.default_rng(seed).uniform(0.5, 2.0, d)
    model.loss_ = float(seed)
    model.history_ = [
        {"iteration": 0, "loss": float(seed), "grad_norm": 0.0, "step": None, "seconds": 0.0,
         "stage": "fit"}
    ]  # fmt: skip
    model.n_iter_, model.converged_, model.n_features_in_ = 0, False, d
    return model


# ---------------------------------------------------------------------------------- round trips
def test_save_and_load_by_the_name_given_to_save(fitted, tmp_path):
    model, demos = fitted
    path = model.save(tmp_path / "dir" / "model")
    assert path == tmp_path / "dir" / "model.npz" and path.is_file()
    for name in (tmp_path / "dir" / "model", str(path), path):
        loaded = hioc.MaxEntIOC.load(name)
        assert loaded.weights_.tobytes() == model.weights_.tobytes()
        assert loaded.history_ == model.history_ and loaded.l2 == 0.01
        np.testing.assert_array_equal(loaded.log_likelihood(demos), model.log_likelihood(demos))
    assert hioc.MaxEntIOC.load(path, progress=True).progress is True  # params can be overridden
    assert [p.name for p in path.parent.iterdir()] == ["model.npz"]  # no temporary file left


def test_header_records_version_and_checksum(saved):
    _, header, _ = saved
    assert header["format_version"] == FORMAT_VERSION == 2
    assert header["kind"] == KIND and header["checksum"].startswith("sha256:")
    assert isinstance(header["hioc_version"], str)


def test_files_of_format_1_still_load(fitted, tmp_path):
    """Version-1 files (no checksum), written as hioc wrote them before."""
    model, _ = fitted
    header = {
        "kind": KIND,
        "format_version": 1,
        "params": {k: v for k, v in model.get_params().items()},
        "extra": {"history": model.history_, "loss": model.loss_, "converged": True},
    }
    path = tmp_path / "old.npz"
    np.savez(path, __header__=np.array(json.dumps(header)), weights=model.weights_)
    loaded = hioc.MaxEntIOC.load(path)
    assert loaded.weights_.tobytes() == model.weights_.tobytes()
    assert loaded.n_iter_ == model.n_iter_ and loaded.converged_ is True


# ------------------------------------------------------------------------------ damaged files
def test_every_truncation_raises_a_model_file_error(saved, tmp_path, monkeypatch):
    path, _, _ = saved
    raw = path.read_bytes()
    bad = tmp_path / "cut.npz"
    bad.write_bytes(raw[:100])
    for n in (0, 1, 22, len(raw) // 2, len(raw) - 1):  # a few through the file system
        bad.write_bytes(raw[:n])
        with pytest.raises(ModelFileError):
            hioc.MaxEntIOC.load(bad)
    # Every length, the bytes handed to the loader in memory (writing ~10^4 files is slow).
    length = [0]
    real = _io.Path.read_bytes
    monkeypatch.setattr(_io.Path, "read_bytes", lambda p: raw[: length[0]] if p == bad else real(p))
    for n in range(len(raw)):
        length[0] = n
        with pytest.raises(ModelFileError):
            hioc.MaxEntIOC.load(bad)
    length[0] = len(raw)
    assert (
        hioc.MaxEntIOC.load(bad).weights_.tobytes() == hioc.MaxEntIOC.load(path).weights_.tobytes()
    )


def test_a_changed_byte_is_caught_by_the_checksum(saved, tmp_path):
    path, _, arrays = saved
    raw = bytearray(path.read_bytes())
    at = raw.find(arrays["weights"].tobytes())
    assert at > 0
    raw[at + 3] ^= 0x10  # one bit of one weight
    bad = tmp_path / "flipped.npz"
    bad.write_bytes(bytes(raw))
    with pytest.raises(ModelFileError, match="checksum|corrupt"):
        hioc.MaxEntIOC.load(bad)


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_random_damage_loads_the_same_model_or_raises_a_model_file_error(saved, tmp_path, data):
    path, _, _ = saved
    raw = bytearray(path.read_bytes())
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    if data.draw(st.booleans()):
        raw = raw[: data.draw(st.integers(0, len(raw)))]
    bad = tmp_path / "damaged.npz"
    bad.write_bytes(bytes(raw))
    try:
        loaded = hioc.MaxEntIOC.load(bad)
    except ModelFileError:
        return
    # Only bytes outside the payload (zip metadata such as timestamps) may have changed.
    assert loaded.weights_.tobytes() == hioc.MaxEntIOC.load(path).weights_.tobytes()


def _forge(path, *, header=None, arrays=None, raw_header=None):
    """Write an npz with the given header and arrays (a valid checksum unless raw_header)."""
    if raw_header is not None:
        np.savez(path, __header__=np.array(raw_header), **(arrays or {}))
        return path
    h = header
    return save_model(path, h["kind"], h["params"], arrays, h["extra"])


@pytest.mark.parametrize(
    ("case", "match"),
    [
        ("empty", "empty"),
        ("npy", r"single \.npy"),
        ("text", "not an .npz"),
        ("foreign zip", "no hioc header"),
        ("list header", "JSON list"),
        ("not json", "not JSON"),
        ("no params", "no 'params'"),
        ("params a list", "'params' is"),
        ("version string", "'format_version'"),
        ("newer version", "newer hioc"),
        ("other kind", "holds a 'hioc.GibbsIOC' model, not a 'hioc.MaxEntIOC'"),
        ("no checksum", "no checksum"),
        ("no weights", "no 'weights' array"),
        ("string weights", "dtype <U"),
        ("nan weights", "NaN"),
        ("2-D weights", "shape"),
        ("empty weights", "empty"),
        ("l2=-5.0", r"invalid parameter: The 'l2' parameter of MaxEntIOC must be a float in \[0.0"),
        ("max_iter='x'", "The 'max_iter' parameter of MaxEntIOC must be an int"),
        ("init=['a']", "The 'init' parameter"),
        ("unknown param", "does not take"),
        ("history garbage", "history record 0"),
        ("loss a string", "'loss'"),
        ("n_features_in wrong", "n_features_in"),
    ],
)
def test_bad_files_raise_typed_errors_naming_the_problem(saved, tmp_path, case, match):
    _, header, arrays = saved
    bad = tmp_path / "bad.npz"
    h = json.loads(json.dumps(header))
    a = dict(arrays)
    if case == "empty":
        bad.write_bytes(b"")
    elif case == "npy":
        np.save(bad.with_suffix(".npy"), arrays["weights"])
        bad = bad.with_suffix(".npy")
    elif case == "text":
        bad.write_bytes(b"not a model at all")
    elif case == "foreign zip":
        with zipfile.ZipFile(bad, "w") as z:
            z.writestr("data.txt", "hello")
    elif case == "list header":
        _forge(bad, raw_header="[1, 2, 3]", arrays=a)
    elif case == "not json":
        _forge(bad, raw_header="{kind: MaxEnt", arrays=a)
    elif case in ("no params", "params a list", "version string", "newer version", "no checksum"):
        h.pop("checksum")
        if case == "no params":
            h.pop("params")
        elif case == "params a list":
            h["params"] = [1, 2]
        elif case == "version string":
            h["format_version"] = "2"
        elif case == "newer version":
            h["format_version"] = FORMAT_VERSION + 1
        _forge(bad, raw_header=json.dumps(h), arrays=a)
    else:
        if case == "other kind":
            h["kind"] = "hioc.GibbsIOC"
        elif case == "no weights":
            a.pop("weights")
        elif case == "string weights":
            a["weights"] = np.array(["1.0", "2.0", "3.0"])
        elif case == "nan weights":
            a["weights"] = np.array([1.0, np.nan, 1.0])
        elif case == "2-D weights":
            a["weights"] = np.ones((3, 1))
        elif case == "empty weights":
            a["weights"] = np.zeros(0)
        elif case == "l2=-5.0":
            h["params"]["l2"] = -5.0
        elif case == "max_iter='x'":
            h["params"]["max_iter"] = "x"
        elif case == "init=['a']":
            h["params"]["init"] = ["a"]
        elif case == "unknown param":
            h["params"]["temperature"] = 1.0
        elif case == "history garbage":
            h["extra"]["history"] = ["not a record"]
        elif case == "loss a string":
            h["extra"]["loss"] = "low"
        elif case == "n_features_in wrong":
            h["extra"]["n_features_in"] = 7
        _forge(bad, header=h, arrays=a)
    with pytest.raises(ModelFileError, match=match) as err:
        hioc.MaxEntIOC.load(bad)
    assert str(bad) in str(err.value)  # the message names the file


def test_path_problems_raise_invalid_parameter_errors_naming_the_path(fitted, tmp_path):
    model, _ = fitted
    (tmp_path / "adir.npz").mkdir()
    for path, match in [
        (tmp_path, "names a directory|is a directory"),
        (str(tmp_path) + os.sep, "names a directory"),
        (tmp_path / "adir.npz", "is a directory"),
        ("", "is empty"),
        ("   ", "is empty"),
        (str(tmp_path / "a\x00b"), "NUL byte"),
        (3, "must be a str or os.PathLike"),
        (b"model.npz", "must be a str or os.PathLike"),
    ]:
        with pytest.raises(InvalidParameterError, match=match):
            model.save(path)
        with pytest.raises(InvalidParameterError):
            hioc.MaxEntIOC.load(path)
    with pytest.raises(InvalidParameterError, match="no saved model at .*missing"):
        hioc.MaxEntIOC.load(tmp_path / "missing")


def test_an_unwritable_directory_gives_a_model_file_error(fitted, tmp_path):
    model, _ = fitted
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):  # running as root: permissions do not bind
            pytest.skip("the directory stays writable for this user")
        with pytest.raises(ModelFileError, match="could not save the model to .*locked"):
            model.save(locked / "model")
    finally:
        locked.chmod(0o700)


# ---------------------------------------------------------------------------------- atomicity
@pytest.mark.parametrize("failing", ["fsync", "replace", "write"])
def test_a_failed_save_leaves_the_old_file_intact(fitted, tmp_path, monkeypatch, failing):
    model, _ = fitted
    path = model.save(tmp_path / "model")
    before = path.read_bytes()
    other = _big_model(7, 50_000)

    def boom(*args, **kwargs):
        raise OSError(28, "No space left on device")

    if failing == "write":
        monkeypatch.setattr(_io.np, "savez", boom)
    else:
        monkeypatch.setattr(_io.os, failing, boom)
    with pytest.raises(ModelFileError, match="No space left on device.*unchanged"):
        other.save(path)
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.npz"]  # the temporary is gone


def _save_killed_mid_write(target, hold):
    """Fork a child that starts an atomic save of ``target`` and stops mid-write; SIGKILL it unless
    ``hold``. Returns ``(pid, temporary)``: the child and the temporary file it left."""
    before = set(target.parent.glob(f".{target.name}.*.tmp"))
    read, write = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: write a few bytes, tell the parent, then wait to be killed
        try:

            def stall(f):
                f.write(b"partial")
                f.flush()
                os.write(write, b"x")
                time.sleep(60)

            _io._atomic_write(target, stall)
        finally:
            os._exit(0)
    os.read(read, 1)
    os.close(read)
    os.close(write)
    if not hold:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    (tmp,) = set(target.parent.glob(f".{target.name}.*.tmp")) - before
    return pid, tmp


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_the_next_save_removes_the_temporaries_of_killed_saves_only(fitted, tmp_path):
    """A save killed mid-write leaves its hidden temporary; the next successful save of the same
    target deletes it, but not the temporary of a save still running, nor another target's, nor
    one it cannot attribute to a dead process unless it is a day old."""
    model, _ = fitted
    target = model.save(tmp_path / "model")
    _, dead = _save_killed_mid_write(target, hold=False)
    running, alive = _save_killed_mid_write(target, hold=True)
    _, other = _save_killed_mid_write(tmp_path / "other.npz", hold=False)
    fresh = tmp_path / f".{target.name}.abc123.tmp"  # an older hioc's name: no process id
    aged = tmp_path / f".{target.name}.elsewhere-1.zz9.tmp"  # another host's
    for p in (fresh, aged):
        p.write_bytes(b"partial")
    day_ago = time.time() - 2 * _io._STALE_AGE
    os.utime(aged, (day_ago, day_ago))
    try:
        assert dead.exists() and alive.exists()
        model.save(target)
        assert not dead.exists() and not aged.exists()
        assert alive.exists() and other.exists() and fresh.exists()
        assert hioc.MaxEntIOC.load(target).weights_.tolist() == model.weights_.tolist()
    finally:
        os.kill(running, signal.SIGKILL)
        os.waitpid(running, 0)
    model.save(target)  # its writer is dead now
    assert not alive.exists() and fresh.exists()


def _kill_trials(target, old_bytes, save, n_trials, rng, duration):
    """Put the old model at ``target``, fork a child that runs ``save()``, SIGKILL it after a random
    delay in [0, 1.3 duration]; return what ``target`` holds after each trial: the weights' first
    entry, or None when it does not load; as ``(that, "mid-write")`` when the kill left a
    temporary file (it landed between the temporary's creation and the rename)."""
    outcomes = []
    for _ in range(n_trials):
        target.write_bytes(old_bytes)
        pid = os.fork()
        if pid == 0:  # the child: save, then leave without running the parent's exit handlers
            try:
                save()
            finally:
                os._exit(0)
        time.sleep(rng.uniform(0.0, 1.3 * duration))
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        try:
            outcomes.append(float(hioc.MaxEntIOC.load(target).weights_[0]))
        except HiocError:
            outcomes.append(None)
        for tmp in target.parent.glob(f".{target.name}.*.tmp"):  # the killed save's temporary
            tmp.unlink()
            outcomes[-1] = (outcomes[-1], "mid-write")
    return outcomes


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_killing_a_save_at_random_moments_leaves_the_old_or_the_new_model(tmp_path):
    """Issue 10 item 2: SIGKILL a process mid-save, many times; the file always loads, as the old
    or the new model. The same harness over an in-place write (the old save) does break files."""
    d = 1_000_000  # 8 MB of weights
    old, new = _big_model(0, d), _big_model(1, d)
    target = tmp_path / "model.npz"
    old_bytes = old.save(tmp_path / "old.npz").read_bytes()
    t0 = time.perf_counter()
    new_bytes = new.save(tmp_path / "new.npz").read_bytes()
    duration = time.perf_counter() - t0
    labels = {float(old.weights_[0]): "old", float(new.weights_[0]): "new", None: "broken"}
    rng = np.random.default_rng(2026)

    trials = _kill_trials(target, old_bytes, lambda: new.save(target), 24, rng, duration)
    mid_write = sum(isinstance(t, tuple) for t in trials)
    trials = [t[0] if isinstance(t, tuple) else t for t in trials]
    counts = {k: [labels[t] for t in trials].count(k) for k in ("old", "new", "broken")}
    print(
        f"kill mid-save, atomic save of {len(new_bytes) / 1e6:.0f} MB ({duration:.3f} s): "
        f"{counts}, {mid_write} kills between the temporary's creation and the rename"
    )
    assert counts["broken"] == 0, counts
    assert mid_write > 0, trials  # the kills did land mid-save
    assert {p.name for p in tmp_path.iterdir()} == {"model.npz", "old.npz", "new.npz"}

    def in_place():  # what save did before: write the target itself, in pieces
        with open(target, "wb") as f:
            for i in range(0, len(new_bytes), 1 << 20):
                f.write(new_bytes[i : i + (1 << 20)])
                f.flush()

    t0 = time.perf_counter()
    in_place()
    duration = time.perf_counter() - t0
    trials = _kill_trials(target, old_bytes, in_place, 12, rng, duration)
    assert not any(isinstance(t, tuple) for t in trials)
    naive = {k: [labels[t] for t in trials].count(k) for k in ("old", "new", "broken")}
    print(f"kill mid-save, in-place write: {naive}")
    assert naive["broken"] > 0, naive  # the harness does see a save that is not atomic
