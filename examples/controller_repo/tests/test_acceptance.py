"""A controller team's acceptance tests, kept in the controller's own repository.

The bench's pytest plugin (installed with the bench: ``pip install hil-bench``) gives the
``hil_run`` fixture; run them against your controller with::

    pytest tests --hil-controller "./build/my-controller --can udp" [--hil-binding icd.toml]

Each test runs one scenario as a sealed LOCKSTEP run and asserts on its verdict and its
gates' figures; a failure prints the failing gates' figures and the report's path.
"""

from __future__ import annotations

from pathlib import Path

SCENARIOS = Path(__file__).parent.parent / "scenarios"


def test_the_quick_activation_check(hil_run):
    result = hil_run(str(SCENARIOS / "quick_activation.toml"))
    assert result.verdict == "PASS", result.explain()


def test_quick_activation_on_a_hot_day_in_japan(hil_run):
    result = hil_run(str(SCENARIOS / "quick_activation.toml"), ambient_c=35.0, profile="JP")
    assert result.verdict == "PASS", result.explain()
    activation = result.gates["activation"]["figures"]
    assert activation["assist_while_disabled_s"] == 0.0, result.explain()
