"""BoxWarpHook: attaches the box-warp forward hook in mmengine's Runner."""
import logging
from collections import Counter
from typing import Any, Iterator, List, Optional

from mmdet.registry import HOOKS
from mmengine.hooks import Hook
from mmengine.logging import MMLogger, print_log

from .box_warp import attach

_NO_CANVAS_KEY = (
    "the {split} pipeline has a ZoomResize, but its PackDetInputs does not "
    "keep 'zoom_canvas_shape' (meta_keys {keys}): the zoom's canvas would "
    "silently be the whole source instead of ZoomResize's scale. Add "
    "'zoom_canvas_shape' to that PackDetInputs' meta_keys. mmdet's "
    'tools/test.py --tta builds such a pipeline when the config has no '
    'tta_pipeline of its own: give the config a tta_pipeline whose '
    "PackDetInputs keeps 'zoom_canvas_shape' (the synthetic configs' "
    'zoom_tta_pipeline).')


def _type_name(transform: dict) -> str:
    kind = transform.get('type', '')
    name = kind if isinstance(kind, str) else getattr(kind, '__name__', '')
    return name.split('.')[-1]


def _transforms(node: Any) -> Iterator[dict]:
    """Every transform dict under a pipeline, inside wrappers such as
    ``TestTimeAug`` / ``RandomChoice`` (lists of lists) too."""
    if isinstance(node, dict):
        if 'type' in node:
            yield node
        for value in node.values():
            if isinstance(value, (list, tuple, dict)):
                yield from _transforms(value)
    elif isinstance(node, (list, tuple)):
        for item in node:
            yield from _transforms(item)


def _pipelines(dataset: Any) -> Iterator[List[dict]]:
    """The pipelines of a dataset config, through dataset wrappers."""
    if not isinstance(dataset, dict):
        return
    if 'pipeline' in dataset:
        yield dataset['pipeline']
    if 'dataset' in dataset:
        yield from _pipelines(dataset['dataset'])
    for inner in dataset.get('datasets', None) or []:
        yield from _pipelines(inner)


def check_zoom_pipelines(cfg: Any) -> None:
    """Raise where a ``ZoomResize`` pipeline drops ``zoom_canvas_shape``.

    Args:
        cfg: a runner's config (its ``{train,val,test}_dataloader``).

    Raises:
        ValueError: naming the split and the fix.
    """
    for split in ('train', 'val', 'test'):
        loader = cfg.get(f'{split}_dataloader') if hasattr(cfg, 'get') \
            else None
        if not loader:
            continue
        for pipeline in _pipelines(loader.get('dataset')):
            steps = list(_transforms(pipeline))
            if not any(_type_name(t) == 'ZoomResize' for t in steps):
                continue
            for pack in steps:
                if _type_name(pack) != 'PackDetInputs':
                    continue
                keys = pack.get('meta_keys')
                if keys is None or 'zoom_canvas_shape' not in keys:
                    raise ValueError(_NO_CANVAS_KEY.format(
                        split=split, keys=keys if keys is None else
                        tuple(keys)))


class ParamwiseSummary(logging.Filter):
    """Swallows mmengine's per-parameter ``paramwise_options -- name:key=
    value`` records (one per parameter and setting: hundreds for a
    detector), counting the parameters of each ``key=value``."""

    PREFIX = 'paramwise_options -- '

    def __init__(self) -> None:
        super().__init__()
        self.groups: Counter = Counter()

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        if not message.startswith(self.PREFIX):
            return True
        self.groups[message[len(self.PREFIX):].rpartition(':')[2]] += 1
        return False

    def summary(self) -> Optional[str]:
        """One line: how many parameters got each setting; None if none."""
        if not self.groups:
            return None
        return 'paramwise_options: ' + ', '.join(
            f'{setting} on {count} parameters'
            for setting, count in sorted(self.groups.items()))


@HOOKS.register_module()
class BoxWarpHook(Hook):
    """Before any train / val / test run, install the forward hook that adds
    the zoom loss to the detector's losses and maps its predictions back to
    the original image (see ``zoomdet_mm.attach``), after checking that
    every ``ZoomResize`` pipeline hands the preprocessor its canvas shape.

    It also condenses mmengine's per-parameter ``paramwise_options`` log
    lines into one line of counts (:class:`ParamwiseSummary`).

    Use: ``custom_hooks = [dict(type='BoxWarpHook')]``.
    """

    priority = 'VERY_HIGH'

    def __init__(self) -> None:
        # The Runner builds its hooks after its logger and before
        # train() builds the optimizer, which logs those lines; no hook
        # point lies between, so the filter goes on here.
        self._logger = MMLogger.get_current_instance()
        self._paramwise: Optional[ParamwiseSummary] = ParamwiseSummary()
        self._logger.addFilter(self._paramwise)

    def before_run(self, runner) -> None:
        if self._paramwise is not None:  # the optimizer is built by now
            self._logger.removeFilter(self._paramwise)
            summary = self._paramwise.summary()
            if summary:
                print_log(summary, logger='current')
            self._paramwise = None
        check_zoom_pipelines(runner.cfg)
        attach(runner.model)
