"""The core imports torch only (docs/design.md sec. 3)."""
import ast
import os.path as osp
import sys
from glob import glob

import zoomdet_mm.structures

ALLOWED = {'torch', 'typing', 'math', '__future__'}


def test_structures_import_torch_and_the_standard_library_only():
    folder = osp.dirname(zoomdet_mm.structures.__file__)
    for path in glob(osp.join(folder, '*.py')):
        tree = ast.parse(open(path).read())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split('.')[0]
                assert top in ALLOWED or top in sys.stdlib_module_names, (
                    f'{osp.basename(path)} imports {name}')
