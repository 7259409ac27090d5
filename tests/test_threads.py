"""The thread and device counts the project chooses (parkour_gym/threads.py) and their variables."""

from __future__ import annotations

import os

import pytest

from parkour_gym import threads


@pytest.mark.parametrize("variable, read", [(threads.BLAS_VARIABLE, threads.blas_threads),
                                            (threads.TORCH_VARIABLE, threads.torch_threads)])
def test_one_thread_by_default_and_the_variable_overrides(monkeypatch, variable, read):
    monkeypatch.delenv(variable, raising=False)
    assert read() == 1
    monkeypatch.setenv(variable, "3")
    assert read() == 3
    monkeypatch.setenv(variable, "0")
    assert read() is None  # the library's own default
    for bad in ("-1", "two", "1.5"):
        monkeypatch.setenv(variable, bad)
        with pytest.raises(ValueError, match=variable):
            read()


def test_one_jax_cpu_device_per_usable_core_by_default(monkeypatch):
    monkeypatch.delenv(threads.JAX_DEVICES_VARIABLE, raising=False)
    cores = len(os.sched_getaffinity(0))
    assert threads.jax_cpu_devices() == cores
    monkeypatch.setenv(threads.JAX_DEVICES_VARIABLE, "0")
    assert threads.jax_cpu_devices() == cores
    monkeypatch.setenv(threads.JAX_DEVICES_VARIABLE, "4")
    assert threads.jax_cpu_devices() == 4
    monkeypatch.setenv(threads.JAX_DEVICES_VARIABLE, "many")
    with pytest.raises(ValueError, match=threads.JAX_DEVICES_VARIABLE):
        threads.jax_cpu_devices()


def test_limited_blas_sets_the_count_inside_and_restores_it_after(monkeypatch):
    threadpoolctl = pytest.importorskip("threadpoolctl")
    import numpy  # noqa: F401  (its BLAS is the one the planners use)

    def counts():
        return [lib["num_threads"] for lib in threadpoolctl.threadpool_info()
                if lib["user_api"] == "blas"]

    before = counts()
    if not before:
        pytest.skip("no BLAS library that threadpoolctl can control")
    with threadpoolctl.threadpool_limits(limits=2, user_api="blas"):
        outside = counts()
        monkeypatch.setenv(threads.BLAS_VARIABLE, "1")
        with threads.limited_blas():
            assert counts() == [1] * len(outside)
        assert counts() == outside  # restored, also where it was not the library's default
        monkeypatch.setenv(threads.BLAS_VARIABLE, "0")
        with threads.limited_blas():
            assert counts() == outside  # 0: no limit set
        monkeypatch.setenv(threads.BLAS_VARIABLE, "1")
        with threads.limited_blas():
            monkeypatch.setenv(threads.BLAS_VARIABLE, "0")
            with threads.limited_blas():  # a block inside another keeps the outer's count
                assert counts() == [1] * len(outside)
            assert counts() == [1] * len(outside)
        assert counts() == outside
    assert counts() == before
