"""``python -m sitl_mock``: vehicle lines with ports, a status line, clean stop; one-line errors."""

import os
import signal
import subprocess
import sys

import pytest

from sitl_mock import MockConfig
from sitl_mock.testing import GroundStation

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _cmd(*args):
    return [sys.executable, "-m", "sitl_mock", *args]


def _ports(n):
    c = MockConfig(estimator="ideal", n_quads=n).with_free_ports()
    return c, ["--api-base-port", str(c.api_base_port), "--local-base-port", str(c.local_base_port),
               "--gcs-port", str(c.gcs_port), "--gcs-local-base-port", str(c.gcs_local_base_port),
               "--bind", "127.0.0.1"]


def test_cli_runs_prints_vehicle_lines_and_stops_on_sigint():
    c, ports = _ports(3)
    p = subprocess.Popen(_cmd("--vehicles", "2", "--rovers", "1", "--speed", "2", *ports), cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = [p.stdout.readline() for _ in range(3)]
        assert [ln.split()[:4] for ln in lines] == [
            ["vehicle", "0:", "sysid", "1"], ["vehicle", "1:", "sysid", "2"], ["vehicle", "2:", "sysid", "3"]]
        assert "rover" in lines[2] and "quadrotor" in lines[0]
        assert f"127.0.0.1:{c.api_base_port + 1}" in lines[1] and str(c.gcs_port) in lines[1]
        # the rover really is there; 60 s: in a fresh checkout the mock compiles its numba
        # kernels (physics, estimator) before its loop sends the first HEARTBEAT, which took
        # over 15 s with the rest of the suite on both cores
        with GroundStation(c.api_base_port + 2, target=3) as gs:
            hb = gs.wait_heartbeat(60)
            assert hb is not None and hb.type == 10
        status = p.stdout.readline()
        assert status.startswith("t=") and "armed=0/3" in status  # plain status line (not a TTY)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    assert "stopped:" in out and "Traceback" not in err


@pytest.mark.parametrize("args, needle", [
    (["--vehicles", "2", "--spawn", "1,2,3"], "--spawn"),
    (["--param", "NOPE=1"], "params.NOPE"),
    (["--loss", "1.5"], "loss"),
    (["--estimator-shared", "1.5"], "estimator_shared"),
    (["--estimator-shared", "0.7", "--estimator-stagger", "-1"], "estimator_stagger_s"),
    (["--home", "47,8"], "--home"),
    (["--fault", "vehicle=9,loss=0.1"], "--fault"),
    (["--signing-key", "/nonexistent/key"], "signing key"),
])
def test_cli_bad_input_is_one_line_exit_2(args, needle, capsys):
    from sitl_mock.__main__ import main
    assert main(args) == 2  # the same entry point as python -m sitl_mock, in-process
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and err[0].startswith("sitl_mock: error:")


def test_cli_shared_noise_reaches_the_fleets_estimator():
    from sitl_mock import MockFleet
    from sitl_mock.__main__ import build_parser, config_from_args
    cfg, _ = config_from_args(build_parser().parse_args(
        ["--vehicles", "3", "--estimator-shared", "0.7", "--estimator-stagger", "2.5"]))
    est = MockFleet(cfg).quads.estimator
    assert (est.shared, est.stagger_s) == (0.7, 2.5)
    cfg, _ = config_from_args(build_parser().parse_args(["--vehicles", "3"]))
    assert MockFleet(cfg).quads.estimator.shared == 0.0   # a real fleet's: every vehicle its own


def test_cli_port_in_use_exit_1(capsys):
    import socket
    from sitl_mock.__main__ import main
    c, ports = _ports(1)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", c.local_base_port))
    try:
        assert main(["--vehicles", "1", "--duration", "1", *ports]) == 1
    finally:
        s.close()
    err = capsys.readouterr().err
    assert str(c.local_base_port) in err and len(err.strip().splitlines()) == 1
