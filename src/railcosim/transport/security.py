"""Addresses and authentication: loopback by default, CURVE keys or a shared token elsewhere.

An address is ``tcp://HOST:PORT`` (HOST an IP address or ``localhost``) or ``ipc://PATH``.
Binding anything but loopback or ipc needs ``allow_remote`` and authentication: CURVE (the
server's secret key and a folder of the public keys of the clients it accepts; the client's
secret key and the server's public key) or a shared token (``RAILCOSIM_TOKEN``; it
authenticates but does not encrypt — prefer CURVE across machines).
"""
from __future__ import annotations

import ipaddress
import os
import re
from dataclasses import dataclass
from pathlib import Path

import zmq

TOKEN_ENV = "RAILCOSIM_TOKEN"
_TCP = re.compile(r"^tcp://(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.\-]+):(?P<port>[0-9]{1,5})$")


def check_address(address: str, bind: bool = False) -> str:
    """``address`` if valid, else ValueError naming the allowed forms."""
    if isinstance(address, str) and address.startswith("ipc://") and len(address) > 6:
        return address
    m = _TCP.match(address) if isinstance(address, str) else None
    if not m or not 0 < int(m["port"]) < 65536:
        raise ValueError(f"{address!r} is no tcp://HOST:PORT (port 1-65535) or ipc://PATH")
    host = m["host"].strip("[]")
    if bind and host != "localhost":
        try:
            ipaddress.ip_address(host)
        except ValueError:
            raise ValueError(f"{address!r}: bind to an IP address, not a host name") from None
    return address


def is_loopback(address: str) -> bool:
    """True for ipc:// and tcp:// on 127.0.0.0/8, ::1 or localhost."""
    if address.startswith("ipc://"):
        return True
    host = _TCP.match(address)["host"].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_bind(bind: str, allow_remote: bool, auth: "ServerAuth | None") -> str:
    """``bind`` if a server may bind it: loopback, or ``allow_remote`` with authentication."""
    check_address(bind, bind=True)
    if not is_loopback(bind):
        if not allow_remote:
            raise ValueError(f"--bind {bind}: not loopback; binding it needs --allow-remote")
        if auth is None or not auth.required():
            raise ValueError(f"--bind {bind}: a non-loopback server needs authentication "
                             "(CURVE keys or a token)")
    return bind


@dataclass(frozen=True)
class ServerAuth:
    """``secret_key``: the server's ``.key_secret`` file; ``client_keys``: folder of the accepted
    clients' ``.key`` files; ``token``: a shared secret (any of them, or none on loopback)."""

    secret_key: Path | None = None
    client_keys: Path | None = None
    token: str | None = None

    @property
    def curve(self) -> bool:
        return self.secret_key is not None

    def required(self) -> bool:
        return self.curve or bool(self.token)


@dataclass(frozen=True)
class ClientAuth:
    """``secret_key``: the client's ``.key_secret``; ``server_key``: the server's ``.key``."""

    secret_key: Path | None = None
    server_key: Path | None = None
    token: str | None = None


def keygen(folder: str | Path, name: str) -> tuple[Path, Path]:
    """Write a CURVE key pair ``NAME.key`` (public) and ``NAME.key_secret`` in ``folder``;
    refuses to overwrite."""
    import zmq.auth
    if not zmq.has("curve"):
        raise ValueError("this libzmq has no CURVE support; use a token (RAILCOSIM_TOKEN)")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    public, secret = folder / f"{name}.key", folder / f"{name}.key_secret"
    for p in (public, secret):
        if p.exists():
            raise ValueError(f"{p} exists; not overwritten")
    pub, sec = zmq.auth.create_certificates(folder, name)
    os.chmod(sec, 0o600)
    return Path(pub), Path(sec)


def _load(path: Path, secret: bool) -> tuple[bytes, bytes | None]:
    import zmq.auth
    try:
        public, sec = zmq.auth.load_certificate(path)
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: no CURVE key file ({exc})") from None
    if secret and sec is None:
        raise ValueError(f"{path}: no secret key (a .key_secret file is needed)")
    return public, sec


def secure_server(ctx: zmq.Context, sock: zmq.Socket, auth: ServerAuth | None):
    """Make ``sock`` a CURVE server accepting the keys in ``auth.client_keys``; returns the
    authenticator thread to stop (or None)."""
    if auth is None or not auth.curve:
        return None
    from zmq.auth.thread import ThreadAuthenticator
    if not zmq.has("curve"):
        raise ValueError("this libzmq has no CURVE support; use a token (RAILCOSIM_TOKEN)")
    if auth.client_keys is None or not Path(auth.client_keys).is_dir():
        raise ValueError(f"client keys: {auth.client_keys} is no folder of public keys")
    public, secret = _load(Path(auth.secret_key), True)
    authenticator = ThreadAuthenticator(ctx)
    authenticator.start()
    authenticator.configure_curve(domain="*", location=str(auth.client_keys))
    sock.curve_secretkey, sock.curve_publickey, sock.curve_server = secret, public, True
    return authenticator


def secure_client(sock: zmq.Socket, auth: ClientAuth | None) -> None:
    """Make ``sock`` a CURVE client of the server whose public key is ``auth.server_key``."""
    if auth is None or auth.secret_key is None:
        return
    if auth.server_key is None:
        raise ValueError("a CURVE client needs the server's public key (cosim.server_key)")
    public, secret = _load(Path(auth.secret_key), True)
    server_public, _ = _load(Path(auth.server_key), False)
    sock.curve_secretkey, sock.curve_publickey, sock.curve_serverkey = secret, public, server_public
