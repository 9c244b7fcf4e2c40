"""ZoomGrid's interface: the table of mappings in its module docstring names
methods that exist, both directions of each."""
import re

import zoomdet_mm.structures.zoom_grid as zoom_grid
from zoomdet_mm.structures import ZoomGrid


def mapping_table():
    """``{what: (source -> zoomed, zoomed -> source)}`` as the docstring's
    table lists them (method names, without their notes)."""
    lines = zoom_grid.__doc__.splitlines()
    rules = [i for i, line in enumerate(lines) if re.fullmatch(r'=+(  +=+)+',
                                                              line)]
    assert len(rules) == 3, 'the table has a header and a closing rule'
    rows = {}
    for line in lines[rules[1] + 1:rules[2]]:
        names = re.findall(r'``(\w+)``', line)
        what = re.split(r'  +', line.strip())[0]
        assert len(names) == 2, f'row {line!r} names two methods'
        rows[what] = tuple(names)
    return rows


def test_the_mapping_table_names_methods_of_both_directions():
    rows = mapping_table()
    assert set(rows) == {'pixels', 'features (per level)', 'points',
                         'boxes'}
    for forward, backward in rows.values():
        assert callable(getattr(ZoomGrid, forward)), forward
        assert callable(getattr(ZoomGrid, backward)), backward

