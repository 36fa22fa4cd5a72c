"""Test set-up.

* Headless MuJoCo rendering must be chosen before MuJoCo is first imported.
* MuJoCo's warnings are captured per test (harnesspick routes them to the ``harnesspick.mujoco`` logger, never to a
  ``MUJOCO_LOG.TXT`` in the working directory): a test that provoked any is given a log of them, with the
  divergences the engine raised, under the session's temporary folder (``<basetemp>/mujoco-logs/<test>.txt``). A
  test fails if MuJoCo warned and the warnings are not all caught divergences: "Nan, Inf or huge value" warnings
  must come with a :class:`~harnesspick.sim.engine.SimulationDiverged` raised by the engine in that test (which the
  test then expects, or the code catches and handles, as a pour rejects a diverged scene), and any other MuJoCo
  warning is a defect to fix.
"""

from __future__ import annotations

import logging
import os
import re

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

_DIVERGENCE = re.compile(r"Nan, Inf or huge value in (QACC|QVEL|QPOS)")


class _Recorder(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.mujoco: list[str] = []
        self.diverged: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        (self.mujoco if record.name == "harnesspick.mujoco" else self.diverged).append(record.getMessage())


_recorder = _Recorder()


def pytest_configure(config: pytest.Config) -> None:
    import harnesspick.sim.engine  # noqa: F401  (installs the MuJoCo warning handler)

    for name in ("harnesspick.mujoco", "harnesspick.sim.engine"):
        logging.getLogger(name).addHandler(_recorder)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None):
    _recorder.mujoco.clear()
    _recorder.diverged.clear()
    yield


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    outcome = yield
    report = outcome.get_result()
    if call.when != "call" or not _recorder.mujoco:
        return
    base = item.config._tmp_path_factory.getbasetemp()  # the session's temporary folder
    log_dir = base / "mujoco-logs"
    log_dir.mkdir(exist_ok=True)
    path = log_dir / (re.sub(r"[^A-Za-z0-9_.-]+", "_", item.nodeid)[-150:] + ".txt")
    path.write_text("MuJoCo warnings:\n" + "\n".join(_recorder.mujoco)
                    + "\n\ndivergences raised by the engine:\n" + "\n".join(_recorder.diverged) + "\n")
    other = [m for m in _recorder.mujoco if not _DIVERGENCE.search(m)]
    uncaught = len(_recorder.mujoco) > len(other) and not _recorder.diverged  # one step(n) may warn n times
    if report.passed and (other or uncaught):
        report.outcome = "failed"
        why = (f"MuJoCo warned {other[:3]}" if other else
               f"MuJoCo warned of {len(_recorder.mujoco)} divergence(s) but the engine raised no SimulationDiverged")
        report.longrepr = f"{why}; the whole log: {path}"
