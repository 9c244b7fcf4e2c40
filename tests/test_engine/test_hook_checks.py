"""BoxWarpHook's two checks outside the zoom: the canvas key of ZoomResize
pipelines, and the condensed paramwise_options log line."""
import logging

import pytest
from mmengine.config import Config
from mmengine.logging import MMLogger, print_log

from zoomdet_mm.engine.hooks import (BoxWarpHook, ParamwiseSummary,
                                     check_zoom_pipelines)

ZOOM = dict(type='ZoomResize', scale=(128, 96), max_source_scale=(256, 192))


def pack(*keys: str) -> dict:
    return dict(type='PackDetInputs',
                meta_keys=('img_id', 'ori_shape', 'img_shape') + keys)


def config(pipeline: list) -> Config:
    return Config(dict(test_dataloader=dict(dataset=dict(
        type='ConcatDataset', datasets=[dict(pipeline=pipeline)]))))


def test_a_pipeline_that_keeps_the_canvas_key_passes():
    check_zoom_pipelines(config([ZOOM, pack('zoom_canvas_shape')]))
    check_zoom_pipelines(config([dict(type='Resize'), pack()]))  # no zoom


@pytest.mark.parametrize('last', [
    pack(), dict(type='PackDetInputs'),
    dict(type='TestTimeAug', transforms=[[dict(type='RandomFlip')],
                                         [pack()]])])
def test_a_zoom_pipeline_that_drops_the_canvas_key_is_named(last):
    with pytest.raises(ValueError, match="test pipeline .*'zoom_canvas_shape'"):
        check_zoom_pipelines(config([ZOOM, last]))


class Records(logging.Handler):
    def __init__(self) -> None:
        super().__init__()
        self.messages = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())


def test_paramwise_lines_become_one_line_of_counts():
    logger = MMLogger.get_instance('paramwise_summary_test')
    records = Records()
    logger.addHandler(records)  # MMLogger does not propagate
    try:
        hook = BoxWarpHook()  # the current logger gets the filter
        assert MMLogger.get_current_instance() is logger
        for name in ('a.bias', 'b.bias', 'c.weight'):
            setting = 'weight_decay=0.0' if name.endswith('bias') else 'lr=1'
            print_log(f'{ParamwiseSummary.PREFIX}{name}:{setting}',
                      logger='current')
        print_log('another line', logger='current')
        summary = hook._paramwise.summary()
    finally:
        logger.removeFilter(hook._paramwise)
        logger.removeHandler(records)
    assert records.messages == ['another line']
    assert summary == ('paramwise_options: lr=1 on 1 parameters, '
                       'weight_decay=0.0 on 2 parameters')
