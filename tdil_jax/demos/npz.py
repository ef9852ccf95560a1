"""Reading .npz demo files byte by byte: every array of the archive is parsed from its .npy
header with pickles refused and sizes checked against the bytes present, so a corrupt,
truncated or pickled file is one `DemoError`, never an unpickle or a huge allocation."""

from __future__ import annotations

import io
import pathlib
import zipfile
import zlib

import numpy as np

from tdil_jax.demos.schema import Checker, DemoError


def _read_array(chk: Checker, data: bytes, what: str) -> np.ndarray:
    """Parses one .npy blob; never unpickles and never trusts the header's size."""
    fmt = np.lib.format
    bad = f"not a valid .npz demo file ({what} is corrupt or truncated)"
    pickled = f"{what} contains pickled objects; refusing to load (demos must hold plain numeric arrays)"
    try:
        bio = io.BytesIO(data)
        version = fmt.read_magic(bio)
        read_header = {(1, 0): fmt.read_array_header_1_0, (2, 0): fmt.read_array_header_2_0}.get(version)
        if read_header is not None:
            shape, _, dtype = read_header(bio)
            if dtype.hasobject:
                raise chk.fail(pickled)
            if int(np.prod(shape, dtype=np.int64)) * dtype.itemsize > len(data) - bio.tell():
                raise chk.fail(bad)
        bio.seek(0)
        return fmt.read_array(bio, allow_pickle=False)
    except DemoError:
        raise
    except ValueError as err:
        if "pickle" in str(err).lower():
            raise chk.fail(pickled) from None
        raise chk.fail(f"{bad}: {err}") from None
    except (OSError, EOFError, TypeError, OverflowError, MemoryError) as err:
        raise chk.fail(f"{bad}: {err}") from None


def read_npz(chk: Checker, path: pathlib.Path) -> dict[str, np.ndarray]:
    """Reads every array of an .npz file without ever unpickling."""
    try:
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError as err:
        raise chk.fail(f"cannot be read ({err.strerror or err})", "check the path and permissions") from None
    if head.startswith(b"\x93NUMPY"):
        _read_array(chk, path.read_bytes(), "the file")  # raises for pickled object arrays
        raise chk.fail("is a single .npy array, not a valid .npz demo file")
    if head[:1] == b"\x80":
        raise chk.fail("contains pickled objects; refusing to load (it is a pickle file, not an .npz)")
    bad = "not a valid .npz demo file (corrupt or truncated)"
    if not head.startswith(b"PK"):
        raise chk.fail(bad)
    out = {}
    try:
        with zipfile.ZipFile(path) as zf:
            for name in zf.namelist():
                if name.endswith("/"):
                    continue
                key = name[:-4] if name.endswith(".npy") else name
                out[key] = _read_array(chk, zf.read(name), f"array {key!r}")
    except DemoError:
        raise
    except (zipfile.BadZipFile, zlib.error, ValueError, OSError, EOFError, NotImplementedError) as err:
        raise chk.fail(f"{bad}: {err}") from None
    return out
