"""Emulated and real machines: network namespaces, hosts files, SSH and the delay stage."""
