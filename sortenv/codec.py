"""Index <-> named-state codec over a mixed-radix product of fields, restricted to valid states.

States are tuples of small integers (one per field).  The *full* index is the mixed-radix
number of the tuple (first field most significant); the *state index* numbers only the
tuples that satisfy the model's validity rule, in increasing full-index order.  Encoding and
decoding are vectorised (arrays in, arrays out) and also accept plain integers.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

__all__ = ["Fields", "StateCodec"]

_CHUNK = 1 << 20  # full indices enumerated at a time


class Fields:
    """The named fields of a state vector, in order, and how many values each takes.

    Code asks a vector for its fields by name, never by a computed offset:
    ``vec[fields["lock"]]``, ``vec[fields.span("left_")]`` (the balls left of every color).
    """

    def __init__(self, names: Sequence[str], radices: Sequence[int]):
        if len(names) != len(radices) or len(set(names)) != len(names):
            raise ValueError(f"fields need distinct names, one per radix: {list(names)} over {list(radices)}")
        self.names = tuple(names)
        self.radices = np.asarray(radices, dtype=np.int64)
        self.radices.flags.writeable = False
        self._index = {n: i for i, n in enumerate(self.names)}

    def __len__(self) -> int:
        return len(self.names)

    def __getitem__(self, name: str) -> int:
        """Position of field ``name``."""
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"no field {name!r}; the fields are {list(self.names)}") from None

    def index(self, *names: str) -> list[int]:
        """Positions of several fields, in the order given."""
        return [self[n] for n in names]

    def span(self, prefix: str) -> slice:
        """The contiguous run of fields whose names start with ``prefix``."""
        at = [i for i, n in enumerate(self.names) if n.startswith(prefix)]
        if not at or at != list(range(at[0], at[-1] + 1)):
            raise KeyError(f"no contiguous fields named {prefix!r}...; the fields are {list(self.names)}")
        return slice(at[0], at[-1] + 1)

    def __repr__(self) -> str:
        return "Fields(" + ", ".join(f"{n}={r}" for n, r in zip(self.names, self.radices.tolist())) + ")"


class StateCodec:
    """Codec for the valid tuples of a mixed-radix state space.

    Args:
        fields: the named fields and their radices (:class:`Fields`).
        valid: function of the field arrays (keyword arguments by name) returning a boolean
            array of the same shape: which tuples are states of the model.
    """

    def __init__(self, fields: Fields, valid: Callable[..., np.ndarray] | None = None):
        if not isinstance(fields, Fields):
            raise TypeError(f"StateCodec takes a Fields layout, got {type(fields).__name__}")
        self.fields = fields
        self.names = fields.names
        self.radices = np.array(fields.radices)
        if np.any(self.radices < 1):
            raise ValueError(f"radices must be >= 1, got {self.radices.tolist()}")
        # place value of each field: first field most significant
        self.place = np.ones(len(self.radices), dtype=np.int64)
        for i in range(len(self.radices) - 2, -1, -1):
            self.place[i] = self.place[i + 1] * self.radices[i + 1]
        self.n_full = int(np.prod(self.radices))
        # the full product is enumerated in chunks: only the valid tuples are kept as fields; one
        # contiguous array per field (a (chunk, fields) broadcast spends its time on rows of a dozen)
        kept, tables = [], []
        for lo in range(0, self.n_full, _CHUNK):
            full = np.arange(lo, min(lo + _CHUNK, self.n_full), dtype=np.int64)
            fields = [full // p % r for p, r in zip(self.place.tolist(), self.radices.tolist())]
            ok = np.ones(full.size, dtype=bool) if valid is None else np.asarray(
                valid(**dict(zip(self.names, fields))), dtype=bool)
            kept.append(full[ok])
            tables.append(np.stack([f[ok] for f in fields], axis=1))
        self.full_of_state = np.concatenate(kept)
        self.n_states = int(self.full_of_state.size)
        #: state index of each full index, -1 for invalid tuples
        self.state_of_full = np.full(self.n_full, -1, dtype=np.int64)
        self.state_of_full[self.full_of_state] = np.arange(self.n_states, dtype=np.int64)
        #: table[s, f] -> value of field f in state s
        self.table = np.ascontiguousarray(np.concatenate(tables))
        self._index = {n: i for i, n in enumerate(self.names)}

    def field(self, name: str) -> np.ndarray:
        """Values of field ``name`` for every state index (a view of :attr:`table`)."""
        return self.table[:, self._index[name]]

    def encode(self, *values, **named):
        """State index of the given field values (positional in field order, or by name).

        Raises ``ValueError`` if a value is out of range or the tuple is not a valid state."""
        if named:
            if values:
                raise ValueError("give field values positionally or by name, not both")
            missing = [n for n in self.names if n not in named]
            extra = [n for n in named if n not in self._index]
            if missing or extra:
                raise ValueError(f"encode needs exactly the fields {list(self.names)}; missing {missing}, unknown {extra}")
            values = tuple(named[n] for n in self.names)
        if len(values) != len(self.names):
            raise ValueError(f"encode needs {len(self.names)} values {list(self.names)}, got {len(values)}")
        full = self.full_index(*values)
        s = self.state_of_full[full]
        if np.any(s < 0):
            raise ValueError(f"{dict(zip(self.names, values))} is not a valid state of this model")
        return s if np.ndim(s) else int(s)

    def full_index(self, *values):
        """Mixed-radix index of the given field values (no validity check beyond ranges)."""
        arrs = [np.asarray(v, dtype=np.int64) for v in values]
        for n, v, r in zip(self.names, arrs, self.radices):
            if np.any((v < 0) | (v >= r)):
                raise ValueError(f"field {n!r}={v.tolist()} is out of range 0..{r - 1}")
        full = sum(v * p for v, p in zip(arrs, self.place))
        return full

    def decode(self, s) -> dict[str, np.ndarray | int]:
        """Field values of state index ``s`` (int or array) as a dict by field name."""
        s_arr = np.asarray(s, dtype=np.int64)
        if np.any((s_arr < 0) | (s_arr >= self.n_states)):
            raise ValueError(f"state index {s_arr.tolist()} is out of range 0..{self.n_states - 1}")
        row = self.table[s_arr]
        if row.ndim == 1:
            return {n: int(row[i]) for i, n in enumerate(self.names)}
        return {n: row[:, i] for i, n in enumerate(self.names)}

    def encode_fields(self, fields: Mapping[str, np.ndarray]):
        """State indices from a mapping of field arrays (unchecked fast path for model builders).

        Returns -1 where the tuple is not a valid state."""
        full = sum(np.asarray(fields[n], dtype=np.int64) * int(p) for n, p in zip(self.names, self.place))
        return self.state_of_full[full]
