"""Which extra a missing import means (the core venv of test_packaging.py
shows the CLI's message with scipy really absent)."""

from __future__ import annotations

import pytest
from rotorlink.errors import RotorlinkError
from rotorlink.extras import MissingExtra, extra_for, missing_extra, require


def test_the_command_s_own_extra_first_then_full() -> None:
    assert extra_for("scipy.stats", "bench") == "bench"
    assert extra_for("matplotlib.pyplot", "fly") == "fly"
    assert extra_for("matplotlib", "view") == "view"
    assert extra_for("scipy", "fly") == "full"  # fly's extra does not bring scipy
    assert extra_for("matplotlib", None) == "full"
    assert extra_for("serial", "info") is None  # a core dependency: a broken install, not an extra


def test_missing_extra_names_command_and_extra() -> None:
    err = missing_extra(ModuleNotFoundError("No module named 'matplotlib'", name="matplotlib"),
                        "fly")
    assert isinstance(err, MissingExtra) and isinstance(err, RotorlinkError)
    assert str(err) == ("`rotorlink fly` needs matplotlib, which is not installed: "
                        "pip install 'rotorlink[fly]'")
    assert missing_extra(ModuleNotFoundError("x", name="rotorlink.nonexistent"), "bench") is None


def test_require() -> None:
    import json

    assert require("json", "bench") is json
    with pytest.raises(MissingExtra, match=r"needs no_such_module_xyz, which is not installed: "
                                           r"pip install 'rotorlink\[bench\]'"):
        require("no_such_module_xyz.sub", "bench")
