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
Blocked numpy columns in flat memory, optionally spooled to disk (pure: numpy).

A run of 1e6 control periods keeps ~36 float64 per tick (state, outputs,
commands, per-period extremes, controller diagnostics) and, where kept, every integrator
step (1 + 7 floats per step, ~10-300 steps per period): as Python lists of arrays that is
gigabytes. Here every per-tick quantity is a :class:`Column`: rows are written into a
preallocated block of :data:`BLOCK` rows; a full block is either kept (in memory) or, with
a spool folder, appended to one raw float64 file per column and its buffer reused, so the
memory of a spooled run does not grow with its length. Readers go block by block
(:meth:`Column.blocks`) or by index; ``np.asarray(column)`` reads the whole column (fine
for short runs, what the old list API gave).
"""
from __future__ import annotations

import array
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

#: Rows per block (a spooled column writes one block at a time).
BLOCK = 4096
_F64 = np.dtype(np.float64)
_SMALL = 1 << 16   # bytes: Column.extend buffers arrays up to this size like rows


def put_floats(pending: array.array[float], values: Any) -> None:
    """
    Append the float64 values of ``values`` (an array or a sequence of numbers) to ``pending``.

    A float64 array goes in by ``tobytes`` (C order whatever the strides; ~0.1 us for a
    state), anything else through numpy.
    """
    if getattr(values, 'dtype', None) is _F64:
        pending.frombytes(values.tobytes())
    else:
        pending.frombytes(np.asarray(values, dtype=np.float64).tobytes())


class Column:
    """
    A growable array of rows of shape ``shape``, kept in blocks.

    Parameters
    ----------
    shape : shape of one row (``()``: scalars).
    dtype : numpy dtype of the rows (float64 for every record quantity, int64 offsets).
    block : rows per block.
    path : spool file: full blocks are appended to it (raw, C order) and freed.

    """

    def __init__(self, shape: tuple[int, ...] = (), dtype: Any = np.float64,
                 block: int = BLOCK, path: str | Path | None = None) -> None:
        self.shape = tuple(shape)
        self.dtype = np.dtype(dtype)
        if self.dtype not in (np.float64, np.int64):
            raise ValueError(f'a column holds float64 or int64, not {self.dtype}')
        self.block = int(block)
        self.path = None if path is None else Path(path)
        self._done: list[np.ndarray] = []  # full blocks kept in memory (no spool)
        self._n_done = 0
        self._buf: np.ndarray | None = None
        self._i = 0
        self._width = int(np.prod(self.shape, dtype=int))
        # Items int64 ('q') or float64 ('d') as the dtype says: the item type varies.
        self._pending: array.array[Any] = array.array('q' if self.dtype.kind in 'iu' else 'd')
        self._room = self.block * self._width
        #: The :class:`Rows` this column is written through (None: on its own).
        self._rows: Rows | None = None
        if self.path is not None:
            self.path.write_bytes(b'')

    @classmethod
    def from_array(cls, values: Any, dtype: Any = np.float64, **kwargs: Any) -> Column:
        """Return a column holding the rows of ``values`` (n, *shape)."""
        values = np.asarray(values, dtype=dtype)
        col = cls(values.shape[1:], dtype, **kwargs)
        col.extend(values)
        return col

    def _new_buffer(self) -> np.ndarray:
        return np.empty((self.block, *self.shape), self.dtype)

    def append(self, value: Any) -> None:
        """Append one row (a scalar, an array of the row shape or a sequence of numbers)."""
        # Rows wait as raw bytes and enter the block in one conversion: a numpy item
        # assignment per row costs ~1 us, this ~0.1-0.2 us (a run appends ~10 per tick).
        if self._rows is not None:
            self._rows.settle()   # the rows written through the group come first
        pending = self._pending
        if isinstance(value, np.ndarray):
            if value.dtype is not self.dtype:
                value = value.astype(self.dtype)
            pending.frombytes(value.tobytes())  # C order, whatever the strides
        elif isinstance(value, (float, int, np.generic)):
            pending.append(value)
        else:
            pending.extend(value)
        if len(pending) >= self._room:
            self._settle()

    def _settle(self) -> None:
        """Move the pending rows into the block buffer (flushing it when full)."""
        pending = self._pending
        if len(pending) % self._width:
            del pending[:]
            raise ValueError(f'a row of {self.shape} needs {self._width} values')
        if pending:
            rows = np.frombuffer(pending, self.dtype).reshape((-1, *self.shape))
            self._pending = array.array(pending.typecode)
            self._put(rows)
        self._room = (self.block - self._i) * self._width

    def extend(self, values: Any) -> None:
        """Append the rows of ``values`` (m, *shape)."""
        if self._rows is not None:
            self._rows.settle()
        if getattr(values, 'dtype', None) is self.dtype and values.nbytes <= _SMALL:
            # A period's kept steps (~10-300 rows): as raw bytes, like append (~0.2 us);
            # a larger array goes to the blocks directly (no second copy of it).
            if values.size % self._width:
                raise ValueError(f'rows of {self.shape} need a multiple of {self._width} '
                                 f'values, got {values.size}')
            self._pending.frombytes(values.tobytes())
            if len(self._pending) >= self._room:
                self._settle()
            return
        self._settle()
        self._put(np.asarray(values, dtype=self.dtype).reshape((-1, *self.shape)))

    def _put(self, values: np.ndarray) -> None:
        pos = 0
        while pos < len(values):
            if self._buf is None:
                self._buf = self._new_buffer()
            take = min(self.block - self._i, len(values) - pos)
            self._buf[self._i:self._i + take] = values[pos:pos + take]
            self._i += take
            pos += take
            if self._i == self.block:
                self._flush()
        self._room = (self.block - self._i) * self._width

    def _flush(self) -> None:
        buf = self._buf
        assert buf is not None  # _put fills a buffer before it flushes one
        if self.path is not None:
            # The block's own buffer (C-contiguous rows), unbuffered: no copy of it.
            with open(self.path, 'ab', buffering=0) as f:
                f.write(buf[:self._i].data)
        else:
            self._done.append(buf)
            self._buf = None  # the kept block is the buffer: no copy
        self._n_done += self._i
        self._i = 0

    def __len__(self) -> int:
        n = self._n_done + self._i + len(self._pending) // self._width
        return n if self._rows is None else n + self._rows.n_pending

    @property
    def spooled(self) -> bool:
        """Whether full blocks go to a file."""
        return self.path is not None

    @property
    def nbytes_memory(self) -> int:
        """Bytes of the rows held in memory (blocks and the current buffer)."""
        held = len(self._done) + (self._buf is not None)
        row = self.dtype.itemsize * int(np.prod(self.shape, dtype=int))
        return held * self.block * row + len(self._pending) * self.dtype.itemsize

    @property
    def nbytes_disk(self) -> int:
        """Bytes written to the spool file."""
        return self.path.stat().st_size if self.path is not None else 0

    def read(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Return a copy of rows [start, stop) (n, *shape)."""
        if self._rows is not None:
            self._rows.settle()
        self._settle()
        n = len(self)
        stop = n if stop is None else min(stop, n)
        start = max(0, start)
        out = np.empty((max(0, stop - start), *self.shape), self.dtype)
        if stop <= start:
            return out
        lo, hi = start, min(stop, self._n_done)
        if hi > lo:
            if self.path is not None:
                mm = np.memmap(self.path, self.dtype, 'r', shape=(self._n_done, *self.shape))
                out[:hi - lo] = mm[lo:hi]
                del mm
            else:
                for b in range(lo // self.block, (hi - 1) // self.block + 1):
                    b0 = b * self.block
                    a, z = max(lo, b0), min(hi, b0 + self.block)
                    out[a - start:z - start] = self._done[b][a - b0:z - b0]
        if stop > self._n_done:
            assert self._buf is not None  # rows past the full blocks are in the buffer
            a = max(start, self._n_done)
            out[a - start:] = self._buf[a - self._n_done:stop - self._n_done]
        return out

    def blocks(self, start: int = 0, stop: int | None = None,
               size: int | None = None) -> Iterator[tuple[int, np.ndarray]]:
        """Yield (offset, rows) over [start, stop) in pieces of at most ``size`` rows."""
        stop = len(self) if stop is None else min(stop, len(self))
        size = self.block if size is None else int(size)
        for a in range(start, stop, size):
            yield a, self.read(a, min(a + size, stop))

    def __getitem__(self, key: Any) -> Any:
        if isinstance(key, (int, np.integer)):
            n = len(self)
            k = int(key) + n if key < 0 else int(key)
            if not 0 <= k < n:
                raise IndexError(f'index {key} out of range for {n} rows')
            row = self.read(k, k + 1)[0]
            return row.item() if row.ndim == 0 else row
        if isinstance(key, slice):
            start, stop, step = key.indices(len(self))
            if step == 1:
                return self.read(start, stop)
        return np.asarray(self)[key]

    def __iter__(self) -> Iterator[Any]:
        for _, rows in self.blocks():
            yield from (rows.tolist() if rows.ndim == 1 else rows)

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        values = self.read()
        return values if dtype is None else values.astype(dtype)

    def __bool__(self) -> bool:
        return len(self) > 0


class Rows:
    """
    Float64 columns written together, one row of all of them at a time.

    A record's tick is 5 columns (t, state, stage position, outputs, set height): a
    :meth:`Column.append` each is ~0.4 us of Python. Here the writer appends the row's
    values, every member's in order, to :attr:`pending` (``array.append`` for a scalar,
    :func:`put_floats` for an array: C calls) and calls :meth:`commit` once; every
    ``chunk`` rows the pending values are split into the members' blocks by one slice
    assignment per member. Members stay ordinary columns for readers (their length
    counts the pending rows; a read or a direct append settles them first).
    """

    def __init__(self, columns: Sequence[Column], chunk: int = 256) -> None:
        if any(c.dtype != _F64 for c in columns):
            raise ValueError('rows hold float64 columns')
        self.columns = tuple(columns)
        self.width = sum(c._width for c in self.columns)
        self.pending = array.array('d')
        self.n_pending = 0   # complete rows in ``pending``
        self._chunk = max(1, int(chunk))
        self._slices = []
        a = 0
        for c in self.columns:
            self._slices.append((c, slice(a, a + c._width)))
            a += c._width
            c._rows = self

    def commit(self) -> None:
        """Close the row just written to :attr:`pending`; reject it if its length is wrong."""
        n = self.n_pending + 1
        if len(self.pending) != n * self.width:
            got = len(self.pending) - self.n_pending * self.width
            del self.pending[self.n_pending * self.width:]
            raise ValueError(f'a row of {[c.shape for c in self.columns]} needs '
                             f'{self.width} values, got {got}')
        self.n_pending = n
        if n >= self._chunk:
            self.settle()

    def settle(self) -> None:
        """Move the pending rows into the member columns."""
        if not self.n_pending:
            return
        rows = np.frombuffer(self.pending, _F64).reshape(self.n_pending, self.width)
        self.pending = array.array('d')
        self.n_pending = 0
        for col, sl in self._slices:
            col._settle()   # its own appends came before these rows
            col._put(rows[:, sl].reshape((-1, *col.shape)))


class Diagnostics:
    """
    Controller diagnostics per period: a float matrix with a fixed key tuple.

    The keys are those of the first appended dict; a key missing later is nan, a key not
    in the first dict is dropped (named in :attr:`dropped`). Reads give dicts, as the list
    of dicts did; :meth:`column` one key's values.
    """

    def __init__(self, block: int = BLOCK, path: str | Path | None = None) -> None:
        self.keys: tuple[str, ...] = ()
        self.dropped: set[str] = set()
        self._block, self._path = block, path
        self._col: Column | None = None
        self._head: tuple[str, ...] | None = None   # keys before the tail of append_with

    def append(self, diag: Mapping[str, float]) -> None:
        """Append one period's diagnostics."""
        if self._col is None:
            self.keys = tuple(diag)
            self._col = Column((len(self.keys),), block=self._block, path=self._path)
        if tuple(diag) == self.keys:  # the usual case: the same keys in the same order
            self._col.append(diag.values())
            return
        self.dropped.update(set(diag) - set(self.keys))
        self._col.append([float(diag.get(k, np.nan)) for k in self.keys])

    def extend(self, keys: Sequence[str], rows: np.ndarray) -> None:
        """Append periods at once: ``rows`` (n, len(keys)), as n dicts of ``keys``."""
        keys = tuple(keys)
        if self._col is None:
            self.keys = keys
            self._col = Column((len(keys),), block=self._block, path=self._path)
        if keys == self.keys:
            self._col.extend(rows)
            return
        for row in rows:
            self.append(dict(zip(keys, row.tolist())))

    def append_with(self, diag: Mapping[str, float], key: str, value: float) -> None:
        """
        Append ``dict(diag, **{key: value})`` without building it.

        For a controller's live diagnostics and its one extra entry
        (``Controller.diagnostics_parts``): while ``diag`` has the keys it had at the
        first period, in the same order, its values go in as they are.
        """
        if self._head is not None and tuple(diag) == self._head:
            col = self._col
            assert col is not None  # _head is set after the first append
            pending = col._pending
            pending.extend(diag.values())
            pending.append(value)
            if len(pending) >= col._room:
                col._settle()
            return
        full = dict(diag)
        full[key] = value
        self.append(full)
        if self.keys == (*diag, key) and key not in diag:
            self._head = tuple(diag)

    def __len__(self) -> int:
        return 0 if self._col is None else len(self._col)

    def _row(self, row: np.ndarray) -> dict[str, float]:
        return dict(zip(self.keys, row.tolist()))

    def __getitem__(self, key: Any) -> Any:
        if self._col is None:
            raise IndexError('no diagnostics recorded')
        if isinstance(key, slice):
            return [self._row(r) for r in self._col[key]]
        return self._row(self._col[key])

    def __iter__(self) -> Iterator[dict[str, float]]:
        if self._col is not None:
            for _, rows in self._col.blocks():
                yield from (self._row(r) for r in rows)

    def matrix(self) -> Column | None:
        """Return the (n, len(keys)) column (None before the first append)."""
        return self._col

    def column(self, key: str, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Return the values of ``key`` over periods [start, stop)."""
        j = self.keys.index(key)  # ValueError before the first append (no keys)
        assert self._col is not None
        n = len(self) if stop is None else min(stop, len(self))
        out = np.empty(max(0, n - start))
        for a, rows in self._col.blocks(start, n):
            out[a - start:a - start + len(rows)] = rows[:, j]
        return out
