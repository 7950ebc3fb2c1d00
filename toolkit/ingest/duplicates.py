"""The duplicate-id check of the experiments reader: the first id equal to an earlier one.

The ids are hashed to 64 bits on their Arrow buffers, in blocks of rows, only to pick candidates;
the candidates are then compared as strings in row order, so a hash collision can only add
candidates, never lose a duplicate. Part of the experiments reader
(:mod:`toolkit.ingest.experiments`).

Memory: a block's byte matrix is rows x its longest id; a block that would hold more than
``_HASH_BYTES`` is halved until it fits, so peak memory is about 9 x ``_HASH_BYTES`` (the matrix
and its 8-byte indices, 36 MiB), or one id's own length when that is longer, whatever the log's
ids. Before, one id of 1 MB among 65,535 short ones asked for 64 GiB of bytes and 512 GiB of
indices.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

__all__: list[str] = []


#: Rows hashed at a time: the block's byte matrix and temporaries stay in cache (and small).
_HASH_BLOCK = 1 << 16

#: Most bytes of one byte matrix (rows x longest id, rounded up to words) [bytes]: a block whose
#: longest id would make more is halved until it fits (or is one id), so that a long id costs
#: its own length, not the block's rows times it (the byte indices beside the matrix are 8 bytes
#: each: 32 MiB at most). Ids of up to 64 bytes fill a whole block of 65536 rows.
_HASH_BYTES = 1 << 22


def _string_hashes(ids: pa.StringArray) -> np.ndarray:
    """A 64-bit hash of every string, computed on the Arrow buffers in blocks of rows."""
    offsets = np.frombuffer(ids.buffers()[1], dtype=np.int32)[
        ids.offset : ids.offset + len(ids) + 1
    ]
    data_buffer = ids.buffers()[2]
    data = np.frombuffer(data_buffer, dtype=np.uint8) if data_buffer else np.zeros(0, np.uint8)
    out = np.empty(len(ids), dtype=np.uint64)
    for start in range(0, len(ids), _HASH_BLOCK):
        block = offsets[start : start + _HASH_BLOCK + 1].astype(np.int64)
        out[start : start + len(block) - 1] = _hash_bounded(data, block)
    return out


def _hash_bounded(data: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """:func:`_hash_block` of the strings ``data[offsets[i]:offsets[i + 1]]``, in halves until
    each byte matrix holds at most ``_HASH_BYTES`` (a string hashes the same in any block)."""
    n = len(offsets) - 1
    width = max(-(-int(np.diff(offsets).max(initial=0)) // 8) * 8, 8)
    if n <= 1 or n * width <= _HASH_BYTES:
        return _hash_block(data, offsets)
    half = n // 2
    return np.concatenate(
        [_hash_bounded(data, offsets[: half + 1]), _hash_bounded(data, offsets[half:])]
    )


def _hash_block(data: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Hashes of the strings ``data[offsets[i]:offsets[i + 1]]``: 8-byte words, mixed in turn.

    Each string's hash mixes its own words only (at least one, zero-padded), never the padding
    up to the block's longest string: a string hashes the same in every block.
    """
    n = len(offsets) - 1
    lengths = np.diff(offsets)
    longest = int(lengths.max(initial=0))
    width = max(-(-longest // 8) * 8, 8)
    matrix = np.zeros((n, width), dtype=np.uint8)
    fixed = bool((lengths == longest).all())
    if longest and fixed:  # fixed width: the buffer is already a matrix
        matrix[:, :longest] = data[offsets[0] : offsets[-1]].reshape(n, longest)
    elif longest:
        index = offsets[:-1, None] + np.arange(longest)
        matrix[:, :longest] = np.take(data, index, mode="clip")
        matrix[np.arange(width)[None, :] >= lengths[:, None]] = 0
    words = matrix.view(np.uint64)
    h = lengths.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
    for w in range(words.shape[1]):
        mixed = (h ^ words[:, w]) * np.uint64(0xBF58476D1CE4E5B9)
        mixed ^= mixed >> np.uint64(29)
        if fixed or w == 0:  # every string of the block has this word
            h = mixed
        else:  # the strings longer than w words only
            np.copyto(h, mixed, where=lengths > 8 * w)
    return h


def _first_duplicate(ids: pa.StringArray) -> int | None:
    """Index of the first string equal to an earlier one, or None when all are unique."""
    sorted_h = _string_hashes(ids)
    sorted_h.sort()  # in place: the common case, no duplicate, needs no second copy
    if not (sorted_h[1:] == sorted_h[:-1]).any():
        return None
    h = _string_hashes(ids)
    order = np.argsort(h, kind="stable")
    same = h[order][1:] == h[order][:-1]
    # Equal hashes: compare the strings themselves (collisions are possible, if unlikely).
    candidates = np.unique(np.concatenate([order[1:][same], order[:-1][same]]))
    values = ids.take(pa.array(candidates)).to_pylist()
    seen: set[str] = set()
    for i, v in sorted(zip(candidates.tolist(), values, strict=True)):
        if v in seen:
            return i
        seen.add(v)
    return None
