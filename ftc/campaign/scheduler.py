"""A Dask scheduler address, checked before anything relies on it.

``ftc campaign --scheduler ADDRESS`` fails fast and on one line when the address is
malformed (bad input, :class:`ftc.FTCError`, exit 2), or when a well-formed address does
not resolve, refuses, does not speak Dask, is not a scheduler, has no worker or never
answers (the environment, :class:`ftc.OutputError`, exit 4; see :mod:`ftc.errors`):

1. :func:`parse_address` checks the syntax: ``tcp://HOST:PORT`` or ``tls://HOST:PORT``
   (a bare ``HOST:PORT`` means ``tcp://``, as in Dask), ``HOST`` a name, an IPv4 address
   or a bracketed IPv6 address, ``PORT`` in 1-65535, nothing else in the address.
2. :func:`probe` opens one connection of its own and reads the handshake a Dask server
   sends first, without sending anything: an 8-byte length, a frame prelude and a
   msgpack map with ``pickle-protocol``. Anything else is refused after at most
   :data:`MAX_HANDSHAKE` bytes. Dask's own client would write its handshake, then read a
   length prefix of any size from the peer and allocate it (an HTTP server's answer reads
   as a length of 3 EiB), and it does not bound the handshake by its ``timeout``: against
   a peer that accepts and stays silent it waits for ever.
3. :func:`connect` then starts ``distributed.Client(address, timeout=...)`` and checks
   that the peer is a scheduler (not a worker) with at least one worker.

Every step shares one deadline (``timeout`` seconds, :data:`CONNECT_TIMEOUT` by default);
name resolution and the probe run on a daemon thread so that a resolver or a peer that
hangs cannot hold the caller past it.
"""

from __future__ import annotations

import ipaddress
import re
import socket
import struct
import threading
import time
from dataclasses import dataclass
from typing import Any

from ftc import FTCError, OutputError

#: Seconds the whole connection (probe, client, first worker) may take by default.
CONNECT_TIMEOUT = 10.0
#: Largest handshake accepted from a peer [bytes] (Dask's is under 100).
MAX_HANDSHAKE = 64 * 1024
#: Schemes ``--scheduler`` accepts.
SCHEMES = ("tcp", "tls")

_LABEL = r"[A-Za-z0-9_]([A-Za-z0-9_-]*[A-Za-z0-9_])?"
_HOSTNAME = re.compile(rf"{_LABEL}(\.{_LABEL})*\.?")
_FORM = "expected tcp://HOST:PORT or tls://HOST:PORT"


@dataclass(frozen=True)
class Address:
    """A checked scheduler address."""

    scheme: str
    host: str  # without brackets for IPv6
    port: int

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.scheme}://{host}:{self.port}"


def parse_address(address: str) -> Address:
    """Check the syntax of a scheduler address; no network access.

    Raises
    ------
    FTCError
        On anything but ``tcp://HOST:PORT``, ``tls://HOST:PORT`` or ``HOST:PORT``.
    """
    text = address.strip()
    bad = f"--scheduler {address!r} is not a scheduler address ({_FORM})"
    if not text or any(c.isspace() for c in text):
        raise FTCError(bad)
    scheme, sep, rest = text.partition("://")
    if not sep:
        scheme, rest = "tcp", text
    scheme = scheme.lower()
    if scheme not in SCHEMES:
        raise FTCError(f"--scheduler {address!r}: scheme {scheme!r} is not supported ({_FORM})")
    if rest.startswith("["):  # [IPv6]:port
        host, sep, port_text = rest[1:].partition("]:")
        if not sep:
            raise FTCError(bad)
        try:
            ipaddress.IPv6Address(host)
        except ValueError:
            raise FTCError(f"--scheduler {address!r}: {host!r} is not an IPv6 address") from None
    else:
        host, sep, port_text = rest.rpartition(":")
        if not sep or not host:
            raise FTCError(f"{bad}: no host and port" if not rest else f"{bad}: no port")
        if not _HOSTNAME.fullmatch(host) or len(host) > 253:
            raise FTCError(f"--scheduler {address!r}: {host!r} is not a host name or address")
    if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise FTCError(f"--scheduler {address!r}: port {port_text!r} is not in 1-65535")
    return Address(scheme, host, int(port_text))


def _recv_exactly(sock: socket.socket, n: int) -> bytes:
    buf = bytearray()
    while len(buf) < n:
        chunk = sock.recv(n - len(buf))
        if not chunk:
            break
        buf += chunk
    return bytes(buf)


def _not_dask(data: bytes) -> str:
    more = "..." if data[16:] else ""
    return f"answered with bytes that are not Dask's protocol ({data[:16]!r}{more})"


def check_handshake(head: bytes, body: bytes) -> dict[str, Any]:
    """The handshake a Dask server sends first, decoded from its 8-byte length ``head`` and
    its ``body``; :class:`ValueError` with the reason when it is not one."""
    import msgpack

    (n,) = struct.unpack("Q", head)
    if len(body) != n:
        raise ValueError("closed the connection in the middle of its handshake")
    (nframes,) = struct.unpack_from("Q", body)
    if not 1 <= nframes <= 16 or 8 * (1 + nframes) > n:
        raise ValueError(_not_dask(head + body))
    lengths = struct.unpack_from(f"{nframes}Q", body, 8)
    start = 8 * (1 + nframes)
    if start + sum(lengths) != n:
        raise ValueError(_not_dask(head + body))
    try:
        msg = msgpack.loads(body[start : start + lengths[0]], raw=False, strict_map_key=False)
    except Exception:  # any msgpack error: not a Dask message
        raise ValueError(_not_dask(head + body)) from None
    if not isinstance(msg, dict) or "pickle-protocol" not in msg:
        raise ValueError(_not_dask(head + body))
    return msg


def _ssl_context() -> Any:
    from distributed.security import Security

    ctx = Security().get_connection_args("client").get("ssl_context")
    if ctx is None:
        raise OutputError(
            "--scheduler tls://...: no TLS client configuration (set distributed.comm.tls.ca-file "
            "and .client.cert/.key in the Dask configuration)"
        )
    return ctx


def probe(addr: Address, timeout: float = CONNECT_TIMEOUT) -> dict[str, Any]:
    """Connect once and read the peer's Dask handshake, within ``timeout`` seconds.

    Returns
    -------
    dict
        The peer's handshake (``compression``, ``python``, ``pickle-protocol``).

    Raises
    ------
    OutputError
        When the name does not resolve, the connection is refused, the peer closes the
        connection, sends something that is not a Dask handshake, or sends nothing within
        ``timeout``.
    """
    ctx = _ssl_context() if addr.scheme == "tls" else None
    state: dict[str, Any] = {"stage": "resolving the host name"}
    deadline = time.monotonic() + timeout

    def left() -> float:
        return max(0.001, deadline - time.monotonic())

    def run() -> None:
        try:
            infos = socket.getaddrinfo(addr.host, addr.port, type=socket.SOCK_STREAM)
            state["stage"] = "connecting"
            err: OSError | None = None
            for family, kind, proto, _, sockaddr in infos:
                sock = socket.socket(family, kind, proto)
                try:
                    sock.settimeout(left())
                    sock.connect(sockaddr)
                    break
                except OSError as exc:
                    sock.close()
                    err = exc
            else:
                raise err or OSError("no address")
            with sock:
                if ctx is not None:
                    state["stage"] = "in the TLS handshake"
                    sock.settimeout(left())
                    sock = ctx.wrap_socket(sock, server_hostname=addr.host)
                state["stage"] = "waiting for the scheduler's handshake"
                sock.settimeout(left())
                head = _recv_exactly(sock, 8)
                if len(head) < 8:
                    raise ValueError(
                        "closed the connection without a Dask handshake"
                        if not head
                        else _not_dask(head)
                    )
                (n,) = struct.unpack("Q", head)
                if not 16 <= n <= MAX_HANDSHAKE:
                    raise ValueError(_not_dask(head + _peek(sock)))
                state["result"] = check_handshake(head, _recv_exactly(sock, n))
        except (OSError, ValueError) as exc:
            state["error"] = exc

    worker = threading.Thread(target=run, name="ftc-scheduler-probe", daemon=True)
    worker.start()
    worker.join(timeout)
    if "result" in state:
        return state["result"]
    exc = state.get("error")
    if exc is None or isinstance(exc, TimeoutError):
        raise OutputError(
            f"--scheduler {addr}: no answer within {timeout:g} s ({state['stage']}): "
            "not a Dask scheduler, or unreachable (--connect-timeout)"
        )
    where = f"cannot reach the Dask scheduler at {addr}"
    if isinstance(exc, socket.gaierror):
        raise OutputError(f"{where}: unknown host ({exc.strerror})")
    if isinstance(exc, ValueError):
        raise OutputError(f"--scheduler {addr}: not a Dask scheduler: the peer {exc}")
    raise OutputError(f"{where}: {exc.strerror or type(exc).__name__}")


def _peek(sock: socket.socket) -> bytes:
    """A few more bytes of a non-Dask peer, for the message (no wait)."""
    try:
        sock.settimeout(0.05)
        return sock.recv(8)
    except OSError:
        return b""


def connect(address: str, timeout: float = CONNECT_TIMEOUT) -> Any:
    """A ``distributed.Client`` on the scheduler at ``address``, checked first.

    Parameters
    ----------
    address
        The scheduler address (:func:`parse_address`).
    timeout
        Seconds for the whole connection: probe, client start, and waiting for a first
        worker.

    Raises
    ------
    FTCError
        On a malformed address (bad input: exit 2).
    OutputError
        On a refused or silent connection, a peer that is not a Dask scheduler, or a
        scheduler without workers after ``timeout`` seconds (the environment: exit 4).
    """
    addr = parse_address(address)
    try:
        from distributed import Client
    except ImportError:
        raise OutputError("--scheduler needs the 'distributed' package") from None
    deadline = time.monotonic() + timeout
    probe(addr, timeout)
    left = max(1.0, deadline - time.monotonic())
    try:
        client = Client(str(addr), timeout=left)
    except Exception as exc:  # the peer spoke Dask but not as a scheduler, or went away
        msg = " ".join(f"{type(exc).__name__}: {exc}".split())
        raise OutputError(f"--scheduler {addr}: not usable as a Dask scheduler ({msg})") from None
    try:
        info = client.scheduler_info()
        if info.get("type") != "Scheduler":
            raise OutputError(
                f"--scheduler {addr}: a Dask {info.get('type', '?')}, not a scheduler"
            )
        if not info.get("workers"):
            try:
                client.wait_for_workers(1, timeout=max(0.5, deadline - time.monotonic()))
            except TimeoutError:
                raise OutputError(
                    f"--scheduler {addr}: the scheduler has no workers (waited {timeout:g} s)"
                ) from None
    except BaseException:
        client.close()
        raise
    return client
