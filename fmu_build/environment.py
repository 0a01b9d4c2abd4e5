"""The record of the build's Python environment that the Python-backed FMU carries in
``resources/``: the embedded interpreter of a host without Python finds its ``prefix``, its
``site-packages`` and its ``libpython`` there (``cores/python/tcpm_model.c`` reads it)."""

from __future__ import annotations

import site
import sys
import sysconfig
from pathlib import Path

__all__ = ["ENV_FILE", "environment_record"]

#: Name of the environment file written into an FMU's ``resources/``.
ENV_FILE = "tcp_muscle_python.json"


def environment_record() -> dict:
    """Describe the running Python environment for an embedded interpreter.

    Returns
    -------
    dict
        ``format`` (1), ``python_version``, ``executable`` (its directory locates a venv's
        ``pyvenv.cfg``), ``prefix``, ``base_prefix``, ``site_packages`` (a list of
        directories) and ``libpython`` (the shared library's path).
    """
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    paths = [*site.getsitepackages(), sysconfig.get_paths()["purelib"]]
    return {
        "format": 1,
        "python_version": sys.version.split()[0],
        "executable": sys.executable,
        "prefix": sys.prefix,
        "base_prefix": sys.base_prefix,
        "site_packages": list(dict.fromkeys(paths)),
        "libpython": str(Path(libdir) / (sysconfig.get_config_var("INSTSONAME") or "")),
    }
