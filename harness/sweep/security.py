"""How ``rise-cbf sweep --scheduler`` connects: TLS, or plain TCP only where it is safe.

A sweep hands dask pickled tasks: whoever can talk to the scheduler can run code on
every worker (and, through the results, on the client). Over plain TCP anyone who
reaches the scheduler's port can. So:

* ``tls://host:port`` uses Dask's TLS security (:class:`distributed.Security`) with the
  CA, certificate and key given by ``--tls-ca-file``, ``--tls-cert`` and ``--tls-key``
  (all three; the files must exist), encryption required;
* ``tcp://`` (or a bare ``host:port``) to a loopback address (``localhost``,
  ``127.0.0.0/8``, ``::1``) is accepted as it is;
* ``tcp://`` to any other address is refused unless ``--allow-insecure-remote`` says the
  user accepts that risk (a private, trusted network);
* TLS options with a ``tcp://`` address are refused (they would be ignored).

The scheduler and its workers are started with the same certificates, e.g.
``dask scheduler --protocol tls --tls-ca-file ca.pem --tls-cert node.pem --tls-key node.key``
(see docs/failure_policy.md#security).
"""
from __future__ import annotations

import ipaddress
import socket
from pathlib import Path
from typing import Optional


class SchedulerSecurityError(ValueError):
    """A scheduler address and security options that do not go together."""


_LOOPBACK_NAMES = ("localhost", "localhost.localdomain", "ip6-localhost", "ip6-loopback")


def split_address(address: str) -> tuple:
    """``(scheme, host, port)`` of a dask address (``tcp`` when no scheme is given)."""
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    rest = rest.rstrip("/")
    if rest.startswith("["):  # [::1]:8786
        host, _, port = rest[1:].partition("]")
        port = port.lstrip(":")
    else:
        host, _, port = rest.rpartition(":") if rest.count(":") == 1 else (rest, "", "")
    return scheme.lower(), host, port


def is_loopback(host: str) -> bool:
    """Whether ``host`` is this machine's loopback interface (by name or address)."""
    if host.lower() in _LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:  # a name: loopback only if every address it resolves to is
        infos = socket.getaddrinfo(host, None)
    except OSError:
        return False
    return bool(infos) and all(ipaddress.ip_address(info[4][0]).is_loopback for info in infos)


def scheduler_security(address: str, ca_file: Optional[str] = None, cert: Optional[str] = None,
                       key: Optional[str] = None, allow_insecure_remote: bool = False):
    """The :class:`distributed.Security` for connecting to ``address`` (None for plain TCP).

    Parameters
    ----------
    address : str
        ``tls://host:port``, ``tcp://host:port`` or ``host:port``.
    ca_file, cert, key : str, optional
        PEM files: the CA that signed the scheduler's certificate, and this client's
        certificate and private key (``tls://`` needs all three).
    allow_insecure_remote : bool
        Accept plain TCP to a non-loopback address.

    Raises
    ------
    SchedulerSecurityError
        Naming what does not fit (see the module docstring).
    """
    scheme, host, _ = split_address(address)
    given = {"--tls-ca-file": ca_file, "--tls-cert": cert, "--tls-key": key}
    if scheme == "tls":
        missing = [name for name, value in given.items() if not value]
        if missing:
            raise SchedulerSecurityError(f"--scheduler {address}: got no {', '.join(missing)}, expected "
                                         "--tls-ca-file, --tls-cert and --tls-key for a tls:// scheduler")
        for name, value in given.items():
            if not Path(value).is_file():
                raise SchedulerSecurityError(f"{name}: got {value!r}, expected an existing PEM file")
        # dask.distributed costs about 0.5 s to import (measured): the checks above run
        # before any sweep starts (rise_cbf.harness.sweep.command), and most sweeps never get here
        from distributed import Security

        return Security(tls_ca_file=str(ca_file), tls_client_cert=str(cert), tls_client_key=str(key),
                        require_encryption=True)
    if scheme != "tcp":
        raise SchedulerSecurityError(f"--scheduler: got the protocol {scheme!r} in {address!r}, expected tls:// "
                                     "(or tcp:// to this machine)")
    if any(given.values()):
        raise SchedulerSecurityError(f"--scheduler {address}: got TLS options for a plain tcp:// address, expected "
                                     "a tls:// address (or no TLS options)")
    if not is_loopback(host) and not allow_insecure_remote:
        raise SchedulerSecurityError(
            f"--scheduler: got {address!r}, plain TCP to a non-loopback address: whoever reaches that scheduler can "
            "run code on its workers and on this machine (dask pickles the tasks and results); expected a tls:// "
            "address with --tls-ca-file, --tls-cert and --tls-key, or --allow-insecure-remote on a network you trust")
    return None
