"""Cache counters of several chains add up; the cache's state is the last chain's."""

from __future__ import annotations

from dataclasses import fields

from torch_mapirl.inference._chains import sum_caches
from torch_mapirl.qstar._region_cache import CACHE_COUNTERS, CacheInfo


def _info(base: int) -> CacheInfo:
    return CacheInfo(**{f.name: base + i for i, f in enumerate(fields(CacheInfo))})


def test_every_counter_adds_up_and_the_state_is_the_last_chains():
    first, last = _info(1), _info(100)
    total = sum_caches([first, last])
    for field in fields(CacheInfo):
        expected = getattr(first, field.name) + getattr(last, field.name)
        if field.name not in CACHE_COUNTERS:
            expected = getattr(last, field.name)
        assert getattr(total, field.name) == expected, field.name
    assert set(CACHE_COUNTERS) < {f.name for f in fields(CacheInfo)}
    assert sum_caches([]) is None and sum_caches([None]) is None
