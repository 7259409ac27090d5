"""``parkour-bench-env --jax`` runs and prints both of issue 36's JAX figures with their aims (a
smoke test, untimed: the figures themselves are docs/jax.md's)."""

from __future__ import annotations

import re

import pytest

pytest.importorskip("jax")

from parkour_gym.bench import jax_env  # noqa: E402
from parkour_gym.bench.env import main  # noqa: E402

SMALL = ["--jax", "--jax-envs", "4", "--jax-steps", "3", "--repeats", "1"]


def test_the_jax_bench_prints_the_loop_and_each_twins_compile_seconds(capsys):
    main([*SMALL, "--jax-ids", "ParkourBot-Bounce-v1", "ParkourBot-Climb-v0"])
    out = capsys.readouterr().out
    assert "4 envs x 3 steps" in out
    speed = re.search(r"ParkourBot-Climb-v2 +(\S+) steps/s +gymnax Pendulum-v1(.*)$", out, re.M)
    assert speed and float(speed.group(1)) > 0
    peer = speed.group(2)
    assert (re.fullmatch(r" +\S+ steps/s +\d+\.\d+x \(aim >= 0.2: (MET|NOT MET)\)", peer)
            or peer == f": gymnax not installed ({jax_env.GYMNAX_INSTALL})"), peer
    rows = re.findall(r"^  (\S+) +(\d+\.\d) s$", out, re.M)
    assert [env_id for env_id, _ in rows] == ["ParkourBot-Bounce-v1", "ParkourBot-Climb-v0"]
    slowest = max(float(seconds) for _, seconds in rows)
    verdict = "MET" if slowest <= 60 else "NOT MET"
    assert re.search(rf"slowest {slowest:.1f} s \(aim <= 60 s each: {verdict}\)", out)


def test_the_peer_column_gives_the_ratio_and_the_verdict(monkeypatch, capsys):
    monkeypatch.setattr(jax_env, "steps_per_second", lambda *args: (3.0e5, 2.0e6))
    monkeypatch.setattr(jax_env, "compile_seconds", lambda *args: 61.0)
    main([*SMALL, "--jax-ids", "ParkourBot-Bounce-v1"])
    out = capsys.readouterr().out
    assert "3e+05 steps/s   gymnax Pendulum-v1      2e+06 steps/s  0.150x (aim >= 0.2: NOT MET)" in out
    assert "slowest 61.0 s (aim <= 60 s each: NOT MET)" in out


def test_without_gymnax_the_peer_column_says_how_to_install_it(monkeypatch, capsys):
    monkeypatch.setattr(jax_env, "steps_per_second", lambda *args: (3.0e5, None))
    monkeypatch.setattr(jax_env, "compile_seconds", lambda *args: 1.0)
    main([*SMALL, "--jax-ids", "ParkourBot-Bounce-v1"])
    out = capsys.readouterr().out
    assert ("gymnax Pendulum-v1: gymnax not installed (pip install flax seaborn && pip install "
            "--no-deps gymnax)") in out
    assert "slowest 1.0 s (aim <= 60 s each: MET)" in out


def test_the_jax_options_must_be_positive():
    with pytest.raises(SystemExit):
        main(["--jax", "--jax-steps", "0"])
