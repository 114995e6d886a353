"""`granflow compile [SCENE.toml ...]`: compile the kernels of scenes ahead of their first run.

numba compiles an engine's kernel on a scene's first run and caches it, once per effect set
(docs/performance.md, "First runs compile"). This command pays that ahead of time: it starts
each scene and takes one step, without writing anything; a preset of ``granflow reproduce``
as the reproduction runs it, with the contact stress measured where the engine can. Then the
engine builds what it can ahead of time (``Stepper.build_ahead_of_time``: the built-in engine
builds its kernels as an extension module, so that a run starts without numba). ``make
install`` runs it for the embedded presets and ``examples/mn01.toml``.
"""

from __future__ import annotations

from pathlib import Path

import click

from granflow.commands._common import console, progress_bar


@click.command("compile")
@click.argument("scenes", nargs=-1, type=click.Path(dir_okay=False, path_type=Path))
def command(scenes: tuple[Path, ...]) -> None:
    """Compile the kernels SCENES need (default: the presets of `granflow reproduce`), so that
    their first run does not wait; kernels already in the cache are only loaded. Several
    scenes compile side by side, one process per core."""
    from granflow.background_figures import usable_cpus
    from granflow.reproduce.pipeline import PRESETS, preset_path

    paths = list(scenes) or [preset_path(name) for name in PRESETS]
    for path in paths:  # every file valid before any compile
        scene_as_run(path)
    workers = min(len(paths), usable_cpus())
    with progress_bar("compile") as progress:
        if workers == 1:
            for path in paths:
                console.print(f"{path.name}: {warm_scene(path, progress)}")
        else:
            for path, state in _warm_side_by_side(paths, workers, progress):
                console.print(f"{path.name}: {state}")


def warm_scene(path: Path, progress) -> str:
    """Compile (or load) the kernels of the scene at ``path`` as its runs will use them; what
    happened, as the command prints it."""
    from granflow.compile_notice import warm_kernels

    scene = scene_as_run(path)
    measured = scene.profile is not None and scene.profile.contact_stress
    spans, ahead = warm_kernels(
        scene.engine_cls(), scene.engine_cfg, scene.run.seed, progress, contact_stress=measured
    )
    if spans is None:
        return f"the {scene.engine_cls.name} engine compiles nothing"
    done = "kernels already in the cache"
    if spans.compiled:
        done = f"compiled in {spans.seconds:.3g} s"
    return done if ahead is None else f"{done}; {ahead}"


def _warm_side_by_side(paths: list[Path], workers: int, progress):
    """``warm_scene`` of each path in a process of its own, ``workers`` at a time: numba
    compiles a kernel on one core, and the kernels of different scenes are independent (the
    kernel cache is safe to share between processes, docs/performance.md). The workers'
    progress events come back through a queue and drive ``progress`` here, so the compile
    notice reads as it does in one process. Yields (path, what happened) in the order given."""
    import multiprocessing
    import queue as queues
    from concurrent.futures import ProcessPoolExecutor

    context = multiprocessing.get_context("spawn")  # (a fork would copy rich's threads)
    events = context.Queue()
    with ProcessPoolExecutor(workers, context, initializer=_set_events, initargs=(events,)) as pool:
        futures = [pool.submit(_warm_in_worker, path) for path in paths]
        for path, future in zip(paths, futures, strict=True):
            while not future.done():
                try:
                    progress(events.get(timeout=0.1))
                except queues.Empty:
                    pass
            yield path, future.result()
    while True:  # the workers have exited, so their last events are in the queue
        try:
            progress(events.get_nowait())
        except queues.Empty:
            break


_events = None  # a worker's queue back to the command's process


def _set_events(events) -> None:
    global _events
    _events = events


def _warm_in_worker(path: Path) -> str:
    return warm_scene(path, _events.put)


def scene_as_run(path: Path):
    """The scene at ``path`` as its runs will be: a preset of `granflow reproduce` as the
    reproduction runs it (the contact stress measured where the engine can), any other scene as
    it is."""
    from granflow.reproduce.pipeline import PRESETS, preset_path, resolve_preset
    from granflow.scene import resolve_scene

    for name in PRESETS:
        if preset_path(name).resolve() == Path(path).resolve():
            return resolve_preset(name)
    return resolve_scene(path)
