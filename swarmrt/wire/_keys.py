"""The swarm key: generating it, loading it from a file or the environment, writing it, checking it."""

from __future__ import annotations

import os
import random
from collections.abc import Mapping

from swarmrt.core.errors import UsageError

__all__ = [
    "KEY_BYTES",
    "KEY_ENV",
    "check_key",
    "generate_key",
    "load_key",
    "write_key",
]


KEY_BYTES = 32
KEY_ENV = "SWARMRT_KEY"

_KEY_FILE_MAX = 4096


def check_key(key: object) -> bytes:
    """``key`` as bytes if it is a key (:data:`KEY_BYTES` bytes), else :class:`ValueError`."""
    if not isinstance(key, bytes | bytearray) or len(key) != KEY_BYTES:
        raise ValueError(f"the key must be {KEY_BYTES} bytes")
    return bytes(key)


def generate_key(rng: random.Random | None = None) -> bytes:
    """A fresh key: from ``rng`` (seeded, for tests and simulations) or from :func:`os.urandom`."""
    return rng.randbytes(KEY_BYTES) if rng is not None else os.urandom(KEY_BYTES)


def _parse_key(text: str, where: str) -> bytes:
    hex_text = "".join(text.split())
    if not hex_text:
        raise UsageError(f"{where}: the key is empty; expected {2 * KEY_BYTES} hex digits")
    try:
        key = bytes.fromhex(hex_text)
    except ValueError:
        raise UsageError(f"{where}: the key is not hex text; expected {2 * KEY_BYTES} hex digits") from None
    if len(key) != KEY_BYTES:
        raise UsageError(f"{where}: the key is {len(key)} bytes, expected {KEY_BYTES} ({2 * KEY_BYTES} hex digits)")
    return key


def load_key(path: str | os.PathLike[str] | None, env: Mapping[str, str]) -> bytes:
    """The swarm key: hex text in the file ``path`` if given, else in ``env[SWARMRT_KEY]``.

    Raises :class:`UsageError` naming the file or variable and what is wrong; the key is never echoed.
    """
    if path is not None:
        where = f"key file {os.fspath(path)!r}"
        try:
            with open(path, encoding="ascii", errors="strict") as f:
                text = f.read(_KEY_FILE_MAX + 1)
        except FileNotFoundError:
            raise UsageError(f"{where}: no such file") from None
        except IsADirectoryError:
            raise UsageError(f"{where}: is a directory") from None
        except PermissionError:
            raise UsageError(f"{where}: permission denied") from None
        except UnicodeDecodeError:
            raise UsageError(f"{where}: the key is not hex text; expected {2 * KEY_BYTES} hex digits") from None
        except OSError as e:
            raise UsageError(f"{where}: cannot read it ({e.strerror})") from None
        if len(text) > _KEY_FILE_MAX:
            raise UsageError(f"{where}: more than {_KEY_FILE_MAX} characters; expected {2 * KEY_BYTES} hex digits")
        return _parse_key(text, where)
    value = env.get(KEY_ENV)
    if value is None:
        raise UsageError(f"no swarm key: give a key file or set the environment variable {KEY_ENV}")
    return _parse_key(value, f"environment variable {KEY_ENV}")


def write_key(path: str | os.PathLike[str], key: bytes) -> None:
    """Write ``key`` as hex text to ``path``, readable by its owner only (mode 0600)."""
    check_key(key)
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        try:
            os.fchmod(fd, 0o600)
            os.write(fd, (key.hex() + "\n").encode("ascii"))
        finally:
            os.close(fd)
    except OSError as e:
        raise UsageError(f"key file {os.fspath(path)!r}: cannot write it ({e.strerror})") from None
