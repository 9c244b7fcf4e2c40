"""Regenerate the benchmark's result tables in a document from results.json.

Replaces the lines between ``<!-- benchmark-tables:begin -->`` and
``<!-- benchmark-tables:end -->`` of the document (``docs/benchmark.md`` by
default) with the tables of a ``results.json`` that
``tools/synthetic_benchmark.py`` wrote: what the run was, the summary
(mean ± std over seeds), the goals and every run. Everything outside the
two marker lines is left as it is, so a re-run of the benchmark cannot leave
the prose's numbers stale. Fails, and writes nothing, when the markers are
missing.

Examples::

    python tools/benchmark_tables.py outputs/benchmark/results.json
    python tools/benchmark_tables.py outputs/demo/results.json \\
        --doc docs/benchmark.md --check     # exit 1 if the doc is stale
"""
import argparse
import sys
from typing import Optional, Sequence

from zoomdet_mm.benchmark import (read_results, render_tables,
                                  replace_marked_block)


def parse_args(argv: Optional[Sequence[str]] = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='\n'.join(__doc__.splitlines()[1:]))
    parser.add_argument('results', help="the benchmark's results.json")
    parser.add_argument('--doc', default='docs/benchmark.md',
                        help='the document whose marked block is replaced')
    parser.add_argument('--source', default=None,
                        help='how the block names its results (default: '
                        'the path given)')
    parser.add_argument('--check', action='store_true',
                        help='write nothing; exit 1 when the document is '
                        'not what this would write')
    return parser.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Replace the document's marked block (or, with ``--check``, compare
    it); 0 when written or up to date, 1 when ``--check`` finds it stale.

    Raises:
        SystemExit: the results or the document's markers are missing or
            wrong (with the fix).
    """
    args = parse_args(argv)
    try:
        results = read_results(args.results)
        with open(args.doc) as f:
            text = f.read()
    except (OSError, ValueError) as error:
        raise SystemExit(str(error)) from error
    try:
        updated = replace_marked_block(
            text, render_tables(results, args.source or args.results))
    except ValueError as error:  # the markers
        raise SystemExit(f'{args.doc}: {error}') from error
    if args.check:
        stale = updated != text
        print(f'{args.doc}: ' + ('stale: run tools/benchmark_tables.py '
                                 f'{args.results} --doc {args.doc}'
                                 if stale else 'up to date'))
        return int(stale)
    if updated != text:
        with open(args.doc, 'w') as f:
            f.write(updated)
    print(f'{args.doc}: tables of {args.results} written')
    return 0


if __name__ == '__main__':
    sys.exit(main())
