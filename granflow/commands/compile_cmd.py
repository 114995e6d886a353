"""`granflow compile [SCENE.toml ...]`: compile the kernels of scenes ahead of their first run.

numba compiles an engine's kernel on a scene's first run and caches it, once per effect set
(docs/performance.md, "First runs compile"). This command pays that ahead of time: it starts
each scene and takes one step, without writing anything; a preset of ``granflow reproduce``
as the reproduction runs it, with the contact stress measured where the engine can. ``make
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
    their first run does not wait; kernels already in the cache are only loaded."""
    from granflow.compile_notice import warm_kernels
    from granflow.reproduce.pipeline import PRESETS, preset_path

    paths = list(scenes) or [preset_path(name) for name in PRESETS]
    resolved = [scene_as_run(path) for path in paths]  # every file valid before any compile
    with progress_bar("compile") as progress:
        for path, scene in zip(paths, resolved, strict=True):
            measured = scene.profile is not None and scene.profile.contact_stress
            spans = warm_kernels(
                scene.engine_cls(),
                scene.engine_cfg,
                scene.run.seed,
                progress,
                contact_stress=measured,
            )
            if spans is None:
                state = f"the {scene.engine_cls.name} engine compiles nothing"
            elif spans.compiled:
                state = f"compiled in {spans.seconds:.3g} s"
            else:
                state = "kernels already in the cache"
            console.print(f"{path.name}: {state}")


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
