# Copyright 2026 afm_ros contributors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
Pure plant model: parameters, derived constants, equations of motion, integrator.

The numba kernels (``contact``, ``friction``, ``dynamics``, ``jacobian``, and the
integrator: ``tableau``, ``linalg``, ``newton``, ``stepcontrol``, ``kinks``, ``radau``) are
cached on disk. numba invalidates a cache per source file only, so a kernel of
``radau.py`` compiled against an older ``dynamics.py`` would be loaded stale (seen here:
wrong code, or a crash in ``NRT_adapt_ndarray_to_python``). The cache therefore lives in
a folder named by a hash of all kernel sources: any edit recompiles every kernel together.
"""
import hashlib
import os
from pathlib import Path
import tempfile
from typing import Literal, TypedDict

import numba


class _KernelOptions(TypedDict):
    cache: bool
    error_model: Literal['python', 'numpy']


#: Options of every numba kernel of the plant and the controllers (``@njit(**KERNEL_OPTIONS)``).
#: ``error_model='numpy'``: a division by zero gives inf or nan, as in numpy, instead of
#: numba's default Python semantics, which test every divisor and raise
#: ZeroDivisionError. The results of every finite division are the same bits (the 100 nm
#: push ends at the same travel to the last digit); a non-finite state is what the
#: integrator already reports (status NOT_FINITE, then an error naming t and x) and what
#: the nodes refuse on the wire. Measured: per slip 0-8 % less kernel time in 5 interleaved
#: ``plant_speed.py --against`` runs (benchmarks/README.md).
KERNEL_OPTIONS: _KernelOptions = {'cache': True, 'error_model': 'numpy'}

_HERE = Path(__file__).resolve().parent
#: Every file a kernel is compiled from, or whose globals a kernel freezes (``tableau.py``;
#: this package's ``KERNEL_OPTIONS``).
KERNEL_SOURCES = ('__init__.py', 'contact.py', 'friction.py', 'dynamics.py', 'jacobian.py',
                  'tableau.py', 'linalg.py', 'newton.py', 'stepcontrol.py', 'kinks.py',
                  'radau.py')


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            return True
    except OSError:
        return False


def kernel_cache_dir() -> Path:
    """Folder of the compiled kernels: ``<base>/numba-<hash of the kernel sources>``."""
    digest = hashlib.sha256(b''.join((_HERE / name).read_bytes()
                                     for name in KERNEL_SOURCES)).hexdigest()[:16]
    bases = [Path(os.environ['NUMBA_CACHE_DIR'])] if os.environ.get('NUMBA_CACHE_DIR') \
        else [_HERE / '__pycache__', Path.home() / '.cache' / 'afm_ros']
    for base in bases:
        if _writable(base):
            return base / f'numba-{digest}'
    return bases[-1] / f'numba-{digest}'  # numba then compiles without caching


# numba.config makes its options at import time (from the environment): nothing declares
# CACHE_DIR for a type checker.
numba.config.CACHE_DIR = str(kernel_cache_dir())  # type: ignore[attr-defined]
