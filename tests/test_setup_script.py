"""scripts/setup.sh derives the bookworm-backports apt source from the machine's own source."""

from __future__ import annotations

import subprocess
from pathlib import Path

SETUP = Path(__file__).resolve().parents[1] / "scripts" / "setup.sh"


def _stanza(apt_etc: Path) -> str:
    cmd = f'GRASPENVS_SETUP_LIB=1 source "{SETUP}"; APT_ETC="{apt_etc}" backports_stanza'
    return subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, check=True, timeout=30).stdout


def test_backports_stanza_from_deb822_source(tmp_path):
    d = tmp_path / "sources.list.d"
    d.mkdir()
    (d / "debian.sources").write_text(
        "Types: deb\nURIs: http://mirror.example/debian\nSuites: bookworm bookworm-updates\n"
        "Components: main contrib\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n\n"
        "Types: deb\nURIs: http://mirror.example/debian-security\nSuites: bookworm-security\n"
        "Components: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n")
    out = _stanza(tmp_path).splitlines()
    assert out == ["Types: deb", "URIs: http://mirror.example/debian", "Suites: bookworm-backports",
                   "Components: main contrib", "Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg"]


def test_backports_stanza_from_one_line_sources_list(tmp_path):
    (tmp_path / "sources.list").write_text(
        "deb http://mirror.example/debian-security bookworm-security main\n"
        "deb http://mirror.example/debian bookworm main non-free\n")
    out = _stanza(tmp_path).splitlines()
    assert out == ["Types: deb", "URIs: http://mirror.example/debian", "Suites: bookworm-backports",
                   "Components: main non-free"]


def test_no_bookworm_source_gives_nothing(tmp_path):
    (tmp_path / "sources.list").write_text("deb http://mirror.example/ubuntu noble main\n")
    assert _stanza(tmp_path) == ""
