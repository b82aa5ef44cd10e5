"""Loading a user's object by ``package.module:attr`` or ``path/to/file.py:attr`` (experts,
query rules), with one clear error naming the option instead of a traceback."""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path

from dadagger.errors import UserError


def import_attr(spec: str, option: str) -> object:
    """The attribute ``attr`` of the module or file named before the last ``:`` of ``spec``."""
    where, _, attr = spec.rpartition(":")
    try:
        if where.endswith(".py"):
            if not Path(where).is_file():
                raise UserError(f"{option} {spec!r}: file {where} not found")
            # registered under a name of its own, as an imported module is: dataclasses (and
            # pickle, typing) look a class's module up in sys.modules
            digest = hashlib.sha256(str(Path(where).resolve()).encode()).hexdigest()[:12]
            name = f"_dadagger_file_{Path(where).stem}_{digest}"
            mod_spec = importlib.util.spec_from_file_location(name, where)
            if mod_spec is None or mod_spec.loader is None:
                raise UserError(f"{option} {spec!r}: cannot load {where}")
            module = importlib.util.module_from_spec(mod_spec)
            sys.modules[name] = module
            try:
                mod_spec.loader.exec_module(module)
            except BaseException:
                sys.modules.pop(name, None)
                raise
        else:
            module = importlib.import_module(where)
    except UserError:
        raise
    except Exception as exc:  # the user's module failed to import: say so, no traceback
        raise UserError(
            f"{option} {spec!r}: cannot import {where}: {type(exc).__name__}: {exc}"
        ) from None
    if not hasattr(module, attr):
        raise UserError(f"{option} {spec!r}: {where} has no attribute {attr!r}")
    return getattr(module, attr)
