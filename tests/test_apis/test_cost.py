"""Timing helpers of zoomdet_mm.apis.cost."""
from zoomdet_mm.apis import allocator_settings
from zoomdet_mm.apis.cost import ALLOCATOR_VARIABLES


def test_allocator_settings_are_the_allocator_variables_set(monkeypatch):
    for name in ALLOCATOR_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    assert allocator_settings() == {}  # glibc's defaults
    monkeypatch.setenv('MALLOC_MMAP_THRESHOLD_', '4294967296')
    monkeypatch.setenv('LD_PRELOAD', '/usr/lib/libjemalloc.so.2')
    monkeypatch.setenv('OMP_NUM_THREADS', '1')  # not the allocator's
    assert allocator_settings() == {
        'MALLOC_MMAP_THRESHOLD_': '4294967296',
        'LD_PRELOAD': '/usr/lib/libjemalloc.so.2'}
