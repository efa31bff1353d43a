"""Options shared by every suite.

Hardware tests are opt-in, never required: `pytest -m hardware --hardware
/dev/ttyUSB0` runs them against a real board; without the option they skip.
"""

import pytest


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--hardware",
        metavar="URL",
        default=None,
        help="run the hardware-marked tests against the board at URL (e.g. /dev/ttyUSB0)",
    )
