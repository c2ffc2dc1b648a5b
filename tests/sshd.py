"""Debian's openssh-server for the tests, run only inside the tests' own network namespaces.

The package is fetched (`apt-get download`) and unpacked into a cache of the user's, never
installed: an installed openssh-server would start a server in the machine's own namespace.
Each server runs in a machine emulated by the test (el_bringup.deployment.machines: a network namespace and
a private mount namespace), where a private /run holds its privilege-separation directory and a
private /etc/passwd adds the `sshd` user it needs; it listens on that machine's address only and
takes the test's throwaway key only.
"""
import os
import shutil
import subprocess
from pathlib import Path

from el_bringup.deployment.machines import private_mounts

CACHE = Path.home() / ".cache" / "el-leader-tracking" / "openssh-server"
PACKAGES = ("openssh-server", "libwrap0")
LIBS = "usr/lib/x86_64-linux-gnu"


def _works(sshd: Path) -> bool:
    try:
        done = subprocess.run([str(sshd), "-V"], capture_output=True, text=True, timeout=10,
                              env=dict(os.environ, LD_LIBRARY_PATH=str(CACHE / LIBS)))
    except OSError:
        return False
    return "OpenSSH" in done.stderr


def fetch_sshd() -> Path | str:
    """The unpacked sshd, or why there is none (the tests that need it skip with that reason)."""
    sshd = CACHE / "usr" / "sbin" / "sshd"
    if sshd.exists() and _works(sshd):
        return sshd
    if shutil.which("apt-get") is None or shutil.which("dpkg-deb") is None:
        return "no apt-get and dpkg-deb to fetch Debian's openssh-server with"
    debs = CACHE / "debs"
    debs.mkdir(parents=True, exist_ok=True)
    for attempt in range(2):
        done = subprocess.run(["apt-get", "download", "-qq", *PACKAGES], cwd=debs, capture_output=True, text=True,
                              timeout=300)
        if done.returncode == 0:
            break
        if attempt == 0:
            subprocess.run(["apt-get", "update", "-qq"], capture_output=True, timeout=600)
    else:
        return f"apt-get download {' '.join(PACKAGES)} failed: {done.stderr.strip()[-200:]}"
    for deb in debs.glob("*.deb"):
        subprocess.run(["dpkg-deb", "-x", str(deb), str(CACHE)], check=True, timeout=120)
    return sshd if _works(sshd) else f"the unpacked {sshd} does not run"


def make_keys(keys: Path) -> tuple[Path, str]:
    """A throwaway host key and user key in ``keys``; (the user's private key, the host's public key line)."""
    keys.mkdir(parents=True, exist_ok=True)
    for name in ("host", "user"):
        subprocess.run(["ssh-keygen", "-q", "-t", "ed25519", "-N", "", "-C", f"el-test-{name}", "-f",
                        str(keys / name)], check=True, timeout=60)
    shutil.copy(keys / "user.pub", keys / "authorized_keys")
    os.chmod(keys / "authorized_keys", 0o600)
    return keys / "user", (keys / "host.pub").read_text().split(" ", 2)[0:2]


def start_sshd(sshd: Path, ns: str, address: str, home: Path, keys: Path) -> subprocess.Popen:
    """An sshd in network namespace ``ns`` (a machine of the test), on ``address``:22 only."""
    home.mkdir(parents=True, exist_ok=True)
    config = home / "sshd_config"
    config.write_text(f"ListenAddress {address}:22\nHostKey {keys / 'host'}\n"
                      f"AuthorizedKeysFile {keys / 'authorized_keys'}\nPasswordAuthentication no\n"
                      "KbdInteractiveAuthentication no\nUsePAM no\nStrictModes no\n"
                      "PermitRootLogin prohibit-password\nPidFile none\nX11Forwarding no\nAllowTcpForwarding no\n")
    passwd = home / "passwd"
    passwd.write_text(Path("/etc/passwd").read_text() + "sshd:x:999:65534:privsep:/run/sshd:/usr/sbin/nologin\n")
    shell = (f"{private_mounts(home)}mount -t tmpfs tmpfs /run && mkdir -m 755 /run/sshd && "
             f"mount --bind {passwd} /etc/passwd && exec {sshd} -D -e -f {config}")
    log = open(home / "sshd.log", "w")  # noqa: SIM115 - sshd writes to it while it runs
    return subprocess.Popen(["ip", "netns", "exec", ns, "unshare", "-m", "sh", "-c", shell], stdout=log,
                            stderr=subprocess.STDOUT, env=dict(os.environ, LD_LIBRARY_PATH=str(CACHE / LIBS)))


def ssh_config(path: Path, user_key: Path, known_hosts: Path, host_key: list, addresses: list[str],
               port: int | None = None) -> Path:
    """A client configuration that uses only the test's key and trusts only the test's host key."""
    known_hosts.write_text("".join(f"{a} {host_key[0]} {host_key[1]}\n" for a in addresses))
    path.write_text(f"Host *\n  IdentityFile {user_key}\n  IdentitiesOnly yes\n  UserKnownHostsFile {known_hosts}\n"
                    f"  StrictHostKeyChecking yes\n  ConnectTimeout 10\n" + (f"  Port {port}\n" if port else ""))
    return path
