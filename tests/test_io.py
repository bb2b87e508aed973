"""Outputs are written atomically: an interrupted write leaves the previous file intact."""

from __future__ import annotations

import json
import os
import re
import resource
import signal
import stat
import time
from pathlib import Path

import numpy as np
import pytest

from mpc_acc import cli
from mpc_acc.errors import InputError, OutputError
from mpc_acc.io import STALE_TEMP_AGE_S, atomic_write, dumps_json, read_input, write_csv


def test_interrupted_write_keeps_previous_file(tmp_path):
    target = tmp_path / "out.csv"
    target.write_text("old,complete\n")

    def writer(fh):
        fh.write("new,partial")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(target, writer)
    assert target.read_text() == "old,complete\n"
    assert [p.name for p in tmp_path.iterdir()] == ["out.csv"]  # no temporary left behind


def test_complete_write_replaces(tmp_path):
    target = tmp_path / "out.csv"
    target.write_text("old\n")
    write_csv(target, {"a": [1.0, 2.0], "b": [3.0, 4.0]})
    assert target.read_text().splitlines() == ["a,b", "1,3", "2,4"]


def test_json_never_writes_nan():
    text = dumps_json({"x": float("nan"), "y": [float("inf"), 1.0]})
    assert json.loads(text) == {"x": None, "y": [None, 1.0]}


def test_cli_reports_interrupt(problems_dir, tmp_path, capsys, monkeypatch):
    csv = tmp_path / "run.csv"
    csv.write_text("previous\n")

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "write_csv", boom)
    rc = cli.main(["simulate", str(problems_dir / "closed_loop_approach.toml"), "--controller", "minjerk",
                   "--set", "simulation.duration=1", "--csv", str(csv)])
    err = capsys.readouterr().err
    assert rc == 130 and "interrupted" in err and "previous" in err
    assert csv.read_text() == "previous\n"


# -- reading only regular files, with a size cap (issue 13) ------------------------------------------


def test_read_input_refuses_what_is_not_a_regular_file(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)  # opening it for reading would wait for a writer for ever
    for path, needle in ((fifo, "is a FIFO"), (Path("/dev/zero"), "is a character device"),
                         (tmp_path, "is a directory"), (tmp_path / "none", "no such file")):
        with pytest.raises(InputError, match=needle):
            read_input(path, 1000, "a TOML problem file")


def test_read_input_caps_the_size(tmp_path):
    f = tmp_path / "big.toml"
    f.write_bytes(b"#" * 1001)
    with pytest.raises(InputError, match="too large"):
        read_input(f, 1000, "a TOML problem file")
    f.write_bytes(b"#" * 1000)
    assert read_input(f, 1000, "a TOML problem file") == b"#" * 1000


# -- output paths (issue 13) -----------------------------------------------------------------------------


@pytest.mark.parametrize(("target", "needle"), [
    ("", "empty output path"), ("{dir}/out.x/", "ends with '/'"), ("{dir}", "is a directory"),
    ("{dir}/null", "character device"), ("{dir}/missing/out.csv", "does not exist"),
    ("{dir}/afile/out.csv", "Not a directory"), ("/proc/mpc_acc_test.csv", "cannot write"),
    ("{dir}/" + "n" * 300, "cannot write: File name too long"),
])
def test_bad_output_paths_are_one_output_error(tmp_path, target, needle):
    (tmp_path / "afile").write_text("x")
    (tmp_path / "null").symlink_to("/dev/null")  # a link: were it replaced, the device would stay
    with pytest.raises(OutputError, match=re.escape(needle)):
        write_csv(target.replace("{dir}", str(tmp_path)), {"a": [1.0]})
    assert not list(tmp_path.glob(".*.tmp"))
    assert not (tmp_path / "out.x").exists()


def test_a_long_name_that_fits_gets_a_temporary_that_fits(tmp_path):
    target = tmp_path / ("n" * 250)  # its temporary with the whole name would be 264 characters
    write_csv(target, {"a": [1.0]})
    assert target.read_text().splitlines() == ["a", "1"]


def test_a_file_size_limit_is_an_output_error(tmp_path):
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    old = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # as the CLI has it: the write fails with EFBIG
    resource.setrlimit(resource.RLIMIT_FSIZE, (1024, hard))
    try:
        with pytest.raises(OutputError, match="File too large"):
            write_csv(tmp_path / "big.csv", {"a": np.arange(1000.0)})
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
        signal.signal(signal.SIGXFSZ, old)
    assert list(tmp_path.iterdir()) == []


def test_a_replaced_file_keeps_its_mode_and_a_new_one_follows_the_umask(tmp_path):
    old = tmp_path / "old.csv"
    old.write_text("x\n")
    old.chmod(0o644)
    write_csv(old, {"a": [1.0]})
    assert stat.S_IMODE(old.stat().st_mode) == 0o644
    old.chmod(0o640)
    write_csv(old, {"a": [1.0]})
    assert stat.S_IMODE(old.stat().st_mode) == 0o640
    mask = os.umask(0o027)
    try:
        write_csv(tmp_path / "new.csv", {"a": [1.0]})
    finally:
        os.umask(mask)
    assert stat.S_IMODE((tmp_path / "new.csv").stat().st_mode) == 0o640


def test_stale_temporaries_of_the_target_are_removed(tmp_path):
    target = tmp_path / "run.csv"
    stale, fresh = tmp_path / ".run.csv.abcd1234.tmp", tmp_path / ".run.csv.efgh5678.tmp"
    other = tmp_path / ".other.csv.abcd1234.tmp"  # another target's: not ours to remove
    for p in (stale, fresh, other):
        p.write_text("partial")
    aged = time.time() - STALE_TEMP_AGE_S - 60
    for p in (stale, other):
        os.utime(p, (aged, aged))
    write_csv(target, {"a": [1.0]})
    assert not stale.exists() and fresh.exists() and other.exists()


def test_sigterm_during_a_write_removes_the_temporary(problems_dir, tmp_path, capsys, monkeypatch):
    csv_path = tmp_path / "run.csv"
    csv_path.write_text("previous\n")

    def terminated_midway(path, columns):
        def writer(fh):
            fh.write("new,partial")
            os.kill(os.getpid(), signal.SIGTERM)  # the CLI's handler turns it into an interruption
            time.sleep(5)  # pragma: no cover - the handler raises before this ends

        return atomic_write(path, writer)

    monkeypatch.setattr(cli, "write_csv", terminated_midway)
    rc = cli.main(["simulate", str(problems_dir / "closed_loop_approach.toml"), "--controller", "minjerk",
                   "--set", "simulation.duration=1", "--csv", str(csv_path)])
    assert rc == 143 and "terminated" in capsys.readouterr().err
    assert csv_path.read_text() == "previous\n"
    assert [p.name for p in tmp_path.iterdir()] == ["run.csv"]
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handler does not outlive main()


def test_json_stdout_carries_only_the_json(capfd, monkeypatch):
    real = cli._COMMANDS["list"]

    def noisy(args):
        os.write(1, b"a solver library writes here\n")  # below Python, as OSQP's printf does
        print("and a stray print")
        return real(args)

    monkeypatch.setitem(cli._COMMANDS, "list", noisy)
    rc = cli.main(["list", "--json"])
    out, err = capfd.readouterr()
    doc = json.loads(out.replace("and a stray print\n", ""))
    assert rc == 0 and "controllers" in doc
    assert "a solver library writes here" in err and "a solver library" not in out


@pytest.mark.parametrize("option", ["--csv", "--plot"])
def test_cli_refuses_bad_output_paths_before_the_run(problems_dir, tmp_path, capsys, option):
    for target in ("", f"{tmp_path}/out.x/", str(tmp_path)):
        rc = cli.main(["simulate", str(problems_dir / "closed_loop_approach.toml"), "--controller", "minjerk",
                       option, target])
        err = capsys.readouterr().err
        assert rc == 2 and err.count("\n") == 1 and option in err, err
    assert [p.name for p in tmp_path.iterdir()] == []


def test_reproduce_out_at_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    assert cli.main(["reproduce", "--out", str(f)]) == 2
    assert "not a folder" in capsys.readouterr().err
