"""BoxWarpHook: attaches the box-warp forward hook in mmengine's Runner."""
from typing import Any, Iterator, List

from mmdet.registry import HOOKS
from mmengine.hooks import Hook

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


@HOOKS.register_module()
class BoxWarpHook(Hook):
    """Before any train / val / test run, install the forward hook that adds
    the zoom loss to the detector's losses and maps its predictions back to
    the original image (see ``zoomdet_mm.attach``), after checking that
    every ``ZoomResize`` pipeline hands the preprocessor its canvas shape.

    Use: ``custom_hooks = [dict(type='BoxWarpHook')]``.
    """

    priority = 'VERY_HIGH'

    def before_run(self, runner) -> None:
        check_zoom_pipelines(runner.cfg)
        attach(runner.model)
