"""The Debian packages some commands need, installed when missing, once the command line is known
to be good (so ``--help`` and a bad argument install nothing).

- ``chromium``: the test suite renders report.html in it;
- ``nftables`` and ``iptables``: runs on several hosts (network namespaces) count, drop and delay
  their links' packets with them.

As root with apt-get, one line says what is installed and why, then apt-get runs quietly; a
failure or a machine without root or apt-get is one line, and the tests that need the package
skip and say why. ``EL_NO_SYSTEM_PACKAGES=1`` refuses every installation.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Sequence

NO_INSTALL_ENV = "EL_NO_SYSTEM_PACKAGES"
WHY = {"chromium": "the browser test renders report.html in chromium",
       "nftables": "deployed runs impair and count their links with nftables and iptables",
       "iptables": "deployed runs impair and count their links with nftables and iptables"}
COMMAND_OF = {"chromium": "chromium", "nftables": "nft", "iptables": "iptables"}
APT_TIMEOUT_S = 900


def needed(command: str, words: Sequence[str]) -> list[str]:
    """The packages ``scripts/el COMMAND WORDS...`` needs, in install order."""
    deployed = any(w in ("--deploy", "--hosts", "deploy") or w.startswith(("--deploy=", "--hosts=")) for w in words)
    if command == "test":
        return ["chromium", "nftables", "iptables"]
    if command == "netsweep" or (command in ("run", "bench") and deployed):
        return ["nftables", "iptables"]
    return []


def missing(packages: Sequence[str]) -> list[str]:
    return [p for p in packages if shutil.which(COMMAND_OF[p]) is None]


def ensure(command: str, words: Sequence[str]) -> None:
    """Install what ``command`` needs and this machine lacks, or say in one line why not."""
    lack = missing(needed(command, words))
    if not lack:
        return
    names = " ".join(lack)
    why = "; ".join(dict.fromkeys(WHY[p] for p in lack))
    if os.environ.get(NO_INSTALL_ENV) == "1":
        _say(f"{names} missing, not installed ({NO_INSTALL_ENV}=1); the tests and runs that need them are skipped "
             f"or refused ({why})")
        return
    if os.geteuid() != 0 or shutil.which("apt-get") is None:
        _say(f"{names} missing and installing needs root and apt-get (apt-get install {names}); the tests that "
             f"need them will be skipped")
        return
    _say(f"installing Debian's {names} ({why})")
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    try:
        for cmd in (["apt-get", "update", "-qq"], ["apt-get", "install", "-y", "-qq", *lack]):
            subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           timeout=APT_TIMEOUT_S)
    except (OSError, subprocess.SubprocessError):
        _say(f"could not install {names} with apt-get; the tests that need them will be skipped")


def _say(text: str) -> None:
    print(f"scripts/el: {text}", file=sys.stderr, flush=True)
