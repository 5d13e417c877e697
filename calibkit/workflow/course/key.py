"""The course key: seals a trainee cell's virtual seed and faults so that only the course decodes
them.

A trainee cell's ``cell.yaml`` holds ``virtual: {sealed: "ck1.…"}`` instead of
``{seed: 7, scenario: …}``: the seed of the virtual robot and the drawn faults (names and sizes),
encrypted and authenticated with the course key (32 random bytes in
``COURSE/trainer/course.key``, made by ``calibkit course new``). The virtual cell's producers
(:mod:`calibkit.workflow.virtual`) unseal it when they generate the files a real cell would
export; the analysis steps, ``calibkit status`` and the report never see it.

Where the producers find the key (:func:`find_key`):

1. ``$CALIBKIT_COURSE_KEY``: the path of the key file (a trainer who keeps the trainer folder
   elsewhere, e.g. on a USB stick or the trainer's account, points the trainees' kernels at it);
2. else ``trainer/course.key`` in a parent folder of the cell (the layout ``calibkit course new``
   writes: ``COURSE/trainees/<name>/`` and ``COURSE/trainer/``).

Trade-off: the producers run in the trainee's own Python process, so whatever key they use, a
trainee who sets out to cheat (reads the key file and decrypts the token, or prints the
simulator's state from a notebook) can. Sealing makes the answer invisible in every file of the
cell, in its notebooks, ``status`` and the report — the places a trainee looks while working —
not secret from a determined reader of the simulator. A course that needs more keeps the
trainer folder outside the trainees' reach and sets ``$CALIBKIT_COURSE_KEY`` only where the
producers run.

The cipher is stdlib-only: a keystream of HMAC-SHA256(key, nonce ‖ counter) blocks XORed with
the JSON payload, then HMAC-SHA256 over nonce ‖ ciphertext (encrypt-then-MAC; a token edited
or sealed with another course's key is refused).
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import os
import secrets
from pathlib import Path

from calibkit.core.errors import CellError

__all__ = ["KEY_ENV", "KEY_FILE", "new_key", "seal", "unseal", "find_key", "write_key",
           "read_key", "sealed_payload"]

#: Environment variable with the path of the course key file.
KEY_ENV = "CALIBKIT_COURSE_KEY"
#: The key file, relative to the course folder.
KEY_FILE = Path("trainer") / "course.key"
_PREFIX = "ck1."
_KEY_HEADER = b"calibkit course key v1\n"


def new_key() -> bytes:
    """32 random bytes (``secrets.token_bytes``)."""
    return secrets.token_bytes(32)


def _stream(key: bytes, nonce: bytes, n: int) -> bytes:
    out = bytearray()
    i = 0
    while len(out) < n:
        out += hmac.new(key, b"enc" + nonce + i.to_bytes(8, "big"), hashlib.sha256).digest()
        i += 1
    return bytes(out[:n])


def _tag(key: bytes, nonce: bytes, ct: bytes) -> bytes:
    return hmac.new(key, b"mac" + nonce + ct, hashlib.sha256).digest()[:16]


def seal(key: bytes, payload: dict) -> str:
    """Encrypt and authenticate a JSON-able ``payload`` with ``key``; returns ``ck1.<base64>``."""
    data = json.dumps(payload, sort_keys=True, separators=(",", ":")).encode()
    nonce = secrets.token_bytes(16)
    ct = bytes(a ^ b for a, b in zip(data, _stream(key, nonce, len(data))))
    return _PREFIX + base64.urlsafe_b64encode(nonce + ct + _tag(key, nonce, ct)).decode()


def unseal(token: str, key: bytes, where: str = "cell.yaml") -> dict:
    """The payload of a :func:`seal` token; CellError if it is malformed or not this key's."""
    fix = ("give the key of the course this cell belongs to ($CALIBKIT_COURSE_KEY=PATH of "
           "COURSE/trainer/course.key); do not edit the sealed line of cell.yaml.")
    try:
        if not token.startswith(_PREFIX):
            raise ValueError("not a ck1 token")
        raw = base64.urlsafe_b64decode(token[len(_PREFIX):].encode())
        nonce, ct, tag = raw[:16], raw[16:-16], raw[-16:]
        if len(raw) < 33:
            raise ValueError("too short")
    except (ValueError, AttributeError, TypeError):
        raise CellError("The sealed virtual cell (virtual.sealed) is not a course token.",
                        where=where, fix=fix) from None
    if not hmac.compare_digest(tag, _tag(key, nonce, ct)):
        raise CellError("The sealed virtual cell does not open with this course key (another "
                        "course's key, or the token was edited).", where=where, fix=fix)
    data = bytes(a ^ b for a, b in zip(ct, _stream(key, nonce, len(ct))))
    return json.loads(data)


def write_key(course: str | os.PathLike, key: bytes) -> Path:
    """Write ``COURSE/trainer/course.key`` (mode 0600); returns its path."""
    from calibkit.cell import atomic_write_bytes

    path = Path(course) / KEY_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write_bytes(path, _KEY_HEADER + key.hex().encode() + b"\n", mode=0o600)


def read_key(path: str | os.PathLike) -> bytes:
    """The key in a key file written by :func:`write_key`; CellError if it is not one."""
    path = Path(path)
    try:
        text = path.read_bytes()
        if not text.startswith(_KEY_HEADER):
            raise ValueError("no header")
        key = bytes.fromhex(text[len(_KEY_HEADER):].decode().strip())
        if len(key) != 32:
            raise ValueError("wrong length")
    except (OSError, ValueError, UnicodeDecodeError) as e:
        raise CellError(f"Not a calibkit course key file ({e}).", where=str(path),
                        fix=f"point ${KEY_ENV} at COURSE/trainer/course.key as written by "
                            "`calibkit course new`.") from None
    return key


def find_key(cell_path: str | os.PathLike) -> bytes:
    """The course key of the cell at ``cell_path``: ``$CALIBKIT_COURSE_KEY``, else
    ``trainer/course.key`` in one of its parent folders."""
    env = os.environ.get(KEY_ENV)
    if env:
        return read_key(env)
    here = Path(cell_path).resolve()
    for parent in [here, *here.parents]:
        if (parent / KEY_FILE).is_file():
            return read_key(parent / KEY_FILE)
    raise CellError("This training cell is sealed by a course, and the course key is not "
                    "found: the virtual robot cannot be opened without it.", where=str(here),
                    fix=f"ask the trainer for the course key and set ${KEY_ENV}=PATH "
                        "(COURSE/trainer/course.key).")


def sealed_payload(cell) -> dict | None:
    """The unsealed payload (``seed``, ``faults``, ``trainee``) of a course cell, or None for a
    cell that is not sealed (the key is looked up on every call: a few µs)."""
    v = cell.config.get("virtual")
    token = v.get("sealed") if isinstance(v, dict) else None
    if token is None:
        return None
    return unseal(token, find_key(cell.path), where=f"{cell.path / 'cell.yaml'}, virtual.sealed")
