"""On a real board (opt in): `pytest -m hardware --hardware /dev/ttyUSB0`.

Needs the root conftest's ``--hardware URL`` option (lead); without it, or
without a URL, these tests are skipped. The board must run rotorlink
firmware (or sit in its ROM bootloader) and be disarmed.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from rotorlink.flash.flasher import flash_image
from rotorlink.flash.image import check_image, load_image

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.hardware


@pytest.fixture
def board_url(request: pytest.FixtureRequest) -> str:
    url = request.config.getoption("--hardware", default=None)
    if not url:
        pytest.skip("no --hardware URL given")
    return str(url)


def test_flash_the_built_firmware(board_url: str, tmp_path: Path) -> None:
    build = subprocess.run(
        ["make", "--no-print-directory", "-s", "firmware"],
        cwd=ROOT, capture_output=True, text=True, timeout=600, check=False,
    )
    assert build.returncode == 0, build.stdout + build.stderr
    elf = tmp_path / "rotorlink.elf"
    elf.write_bytes((ROOT / "build" / "fw" / "rotorlink.elf").read_bytes())
    header = check_image(load_image(elf))
    result = flash_image(elf, board_url)
    assert result.board is not None
    assert result.board.fw_version == header.version
    assert result.board.build_id == header.build_id
    assert result.board.image_state == "VALID"
    assert result.board.platform == "STM32F405"
    again = flash_image(elf, board_url, verify="boot-crc")  # and once more, the fast way
    assert again.board is not None and again.board.image_state == "VALID"
