"""mmdet's ``tools/analysis_tools/benchmark.py`` for zoom configs.

mmdet's inference benchmark builds the detector and calls its
``test_step`` itself, outside the Runner, where no ``BoxWarpHook`` runs:
on a ZoomDet config the preprocessor stops it. This drop-in runs mmdet's
tool unchanged (the same arguments, the same output) with the one change
that the model it builds gets the box-warp hook (``zoomdet_mm.attach``),
so the timed step is the zoom's whole test step. ``--task dataloader`` and
``--task dataset`` build no model and are mmdet's as they are (they work
on zoom configs directly). Like mmdet's, ``--task inference`` needs a GPU.
Example::

    python tools/analysis/benchmark.py CONFIG --checkpoint CHECKPOINT \\
        --task inference
"""
import importlib.util
import os.path as osp
import sys
from types import ModuleType
from typing import Optional, Sequence

import mmdet

try:
    from mmdet.utils.benchmark import InferenceBenchmark
except AttributeError as error:  # its annotations use psutil.Process
    raise ImportError("mmdet's benchmark tool needs psutil (pip install "
                      'psutil; requirements/runtime.txt)') from error

from zoomdet_mm.apis import attach
from zoomdet_mm.engine.box_warp import unwrap_detector, zoom_preprocessor

MMDET_BENCHMARK = osp.join(osp.dirname(mmdet.__file__), '.mim', 'tools',
                           'analysis_tools', 'benchmark.py')


class ZoomInferenceBenchmark(InferenceBenchmark):
    """mmdet's ``InferenceBenchmark`` whose model has the box-warp hook
    when it zooms."""

    #: what the last ``run`` returned (mmdet's ``main`` drops it)
    last_results: Optional[dict] = None

    def run(self, repeat_num: int = 1) -> dict:
        ZoomInferenceBenchmark.last_results = super().run(repeat_num)
        return ZoomInferenceBenchmark.last_results

    def _init_model(self, checkpoint: str, is_fuse_conv_bn: bool):
        model = super()._init_model(checkpoint, is_fuse_conv_bn)
        if zoom_preprocessor(unwrap_detector(model)) is not None:
            attach(model)
        return model


def mmdet_tool() -> ModuleType:
    """mmdet's benchmark script as a module, its inference benchmark
    replaced by :class:`ZoomInferenceBenchmark`."""
    spec = importlib.util.spec_from_file_location('mmdet_benchmark_tool',
                                                  MMDET_BENCHMARK)
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    tool.InferenceBenchmark = ZoomInferenceBenchmark
    return tool


def main(argv: Optional[Sequence[str]] = None) -> Optional[dict]:
    """mmdet's tool on ``argv`` (default ``sys.argv``); the inference
    benchmark's results (``avg_fps``, ``fps_list``), None for the other
    tasks."""
    ZoomInferenceBenchmark.last_results = None
    tool = mmdet_tool()
    saved = sys.argv
    if argv is not None:  # mmdet's parse_args reads sys.argv
        sys.argv = [MMDET_BENCHMARK, *argv]
    try:
        tool.main()
    finally:
        sys.argv = saved
    return ZoomInferenceBenchmark.last_results


if __name__ == '__main__':
    main()
