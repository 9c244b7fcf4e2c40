"""The tools are command lines over the package: none edits ``sys.path`` or
imports another tool (what two tools share lives in ``zoomdet_mm``)."""
import ast
import glob
import os.path as osp

REPO = osp.dirname(osp.dirname(osp.dirname(osp.abspath(__file__))))


def _tools() -> dict:
    paths = glob.glob(osp.join(REPO, 'tools', '**', '*.py'), recursive=True)
    return {p: ast.parse(open(p).read()) for p in sorted(paths)}


def test_no_tool_edits_sys_path_or_imports_a_sibling():
    tools = _tools()
    names = {osp.splitext(osp.basename(p))[0] for p in tools}
    assert {'synthetic_benchmark', 'demo', 'sliced_eval'} <= names
    problems = []
    for path, tree in tools.items():
        where = osp.relpath(path, REPO)
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr == 'path' \
                    and isinstance(node.value, ast.Name) \
                    and node.value.id == 'sys':
                problems.append(f'{where}:{node.lineno} uses sys.path')
            if isinstance(node, ast.Import):
                imported = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                imported = [node.module]
            else:
                continue
            problems += [f'{where}:{node.lineno} imports the tool {name}'
                         for name in imported
                         if name.split('.')[0] in names]
    assert not problems, problems
