"""Time the zoom core against one bilinear warp of a 3x800x1333 canvas.

Every figure is a ratio to the warp measured in the same run, so the numbers
carry across machines. Goals (zoom-core issue): forward box transform of
1,000 boxes <= 1.0x, backward <= 0.1x, magnification + zoom loss (forward and
backward) of 300 small boxes <= 1.5x with <= 50 MB extra peak memory.

Example::

    python tools/analysis/benchmark_zoom_core.py --repeat 20
"""
import argparse
import json
import multiprocessing as mp
from typing import Dict

import torch

from zoomdet_mm.apis.cost import time_round_robin
from zoomdet_mm.structures import ZoomGrid, zoom_loss

CANVAS = (800, 1333)
SOURCE = (1600, 2666)


def make_case(device: str, seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    # an OffsetNet-like field: stride 8 over the canvas, smooth, a few
    # percent of the image
    offsets = (torch.rand(1, 2, 13, 21, generator=gen) * 2 - 1) * 0.04
    offsets = torch.nn.functional.interpolate(
        offsets, size=(100, 167), mode='bilinear', align_corners=False)
    images = torch.rand(1, 3, *SOURCE, generator=gen)
    h, w = SOURCE

    def boxes(n, lo, hi):
        wh = lo + torch.rand(n, 2, generator=gen) * (hi - lo)
        xy = torch.rand(n, 2, generator=gen) * (torch.tensor([w, h]) - wh)
        return torch.cat([xy, xy + wh], 1)

    return (offsets.to(device), images.to(device), boxes(1000, 4, 200),
            boxes(300, 6, 32))


def measure_times(device: str, repeat: int) -> Dict[str, float]:
    offsets, images, boxes, small = make_case(device)
    base = ZoomGrid.from_offsets(offsets, SOURCE, CANVAS)
    boxes, small = boxes.to(device), small.to(device)
    zoomed = base.to_zoomed([boxes])[0]

    def fresh() -> ZoomGrid:  # no cached search structure
        return ZoomGrid(base.grid, base.src_shapes, base.out_shapes)

    def magnification_step(grid_tensor):
        grid = ZoomGrid(grid_tensor, base.src_shapes, base.out_shapes)
        loss = zoom_loss(grid.magnification([small])[0])
        loss.backward()

    def magnification_from_grid():
        magnification_step(base.grid.detach().requires_grad_())

    def magnification_from_offsets():
        off = offsets.detach().requires_grad_()
        grid = ZoomGrid.from_offsets(off, SOURCE, CANVAS)
        zoom_loss(grid.magnification([small])[0]).backward()

    def no_grad(fn):
        def run():
            with torch.no_grad():
                return fn()
        return run

    steps = dict(
        warp=no_grad(lambda: base.warp(images)),
        grid_from_offsets=no_grad(
            lambda: ZoomGrid.from_offsets(offsets, SOURCE, CANVAS)),
        forward_1000=no_grad(lambda: fresh().to_zoomed([boxes])),
        forward_1000_exact=no_grad(
            lambda: fresh().to_zoomed([boxes], 'exact')),
        backward_1000=no_grad(lambda: base.to_source([zoomed])),
        magnification_loss_300=magnification_from_grid,
        magnification_loss_300_with_grid=magnification_from_offsets)
    return time_round_robin(steps, repeat, device)


def _status_kib(field: str) -> int:
    with open('/proc/self/status') as f:
        for line in f:
            if line.startswith(field + ':'):
                return int(line.split()[1])
    raise KeyError(field)


def _peak_child(device: str, queue) -> None:
    offsets, _, _, small = make_case(device)
    base = ZoomGrid.from_offsets(offsets, SOURCE, CANVAS)
    grid_tensor = base.grid.detach().requires_grad_()
    small = small.to(device)
    if device == 'cuda':
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
        start = torch.cuda.memory_allocated()
    else:
        # Reset the resident high-water mark (Linux >= 4.0), so the set-up
        # above does not hide the step's peak.
        with open('/proc/self/clear_refs', 'w') as f:
            f.write('5')
        start = _status_kib('VmRSS')
    grid = ZoomGrid(grid_tensor, base.src_shapes, base.out_shapes)
    zoom_loss(grid.magnification([small])[0]).backward()
    if device == 'cuda':
        queue.put((torch.cuda.max_memory_allocated() - start) / 2**20)
    else:
        queue.put((_status_kib('VmHWM') - start) / 1024)


def measure_peak_mb(device: str) -> float:
    """Extra peak memory of one magnification + loss step (forward and
    backward into the grid, whose gradient buffer counts), in a fresh
    process: CPU, growth of the resident set over its reset high-water mark;
    CUDA, the allocator's peak."""
    ctx = mp.get_context('spawn')
    queue = ctx.Queue()
    proc = ctx.Process(target=_peak_child, args=(device, queue))
    proc.start()
    value = queue.get()
    proc.join()
    return value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--device', default='cpu')
    parser.add_argument('--repeat', type=int, default=10)
    parser.add_argument('--threads', type=int, default=0,
                        help='torch CPU threads (0: torch default)')
    parser.add_argument('--json', help='also write the results here')
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    times = measure_times(args.device, args.repeat)
    peak = measure_peak_mb(args.device)
    warp = times['warp']
    goals = dict(forward_1000=1.0, backward_1000=0.1,
                 magnification_loss_300=1.5)
    print(f'device={args.device} threads={torch.get_num_threads()} '
          f'source={SOURCE} canvas={CANVAS} repeat={args.repeat} '
          '(medians, steps in alternating round-robin)')
    print(f'{"step":36s} {"ms":>9s} {"x warp":>8s} {"goal":>6s}')
    for name, t in times.items():
        goal = goals.get(name)
        mark = '' if goal is None else (
            f'<={goal:g} ' + ('ok' if t / warp <= goal else 'MISS'))
        print(f'{name:36s} {t * 1e3:9.2f} {t / warp:8.3f} {mark}')
    print(f'magnification + loss extra peak memory: {peak:.1f} MB '
          f'(goal <= 50 MB: {"ok" if peak <= 50 else "MISS"})')
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(dict(times_s=times, ratios={k: v / warp for k, v in
                                                  times.items()},
                           peak_mb=peak, device=args.device,
                           threads=torch.get_num_threads()), f, indent=2)


if __name__ == '__main__':
    main()
