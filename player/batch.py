"""``geovideo batch``: a library of clips encoded, each clip one task, here or on a Dask
cluster (``dask.distributed``, the optional extra ``cluster``), resumable.

Each clip becomes ``DIR/NAME.gvs`` (NAME: the clip's folder or file name without its
suffix), written under a temporary name and renamed once complete, so a run that stops
leaves no half-written file; a later run skips every output that opens complete. A task
returns the file's bytes to the client, which writes them: the cluster's workers need the
clips, not the output folder. The bytes are those of ``geovideo encode`` with the same
options, wherever they were made.
"""

from __future__ import annotations

import argparse
import glob as globmod
import sys
import time
from pathlib import Path

from geovideo.codec.container import GvsFile, bits_per_vertex
from geovideo.codec.errors import FormatError


def clips(specs: list[str]) -> list[str]:
    """The clips of each spec, in order: a MANIFEST (a text file: one MESHES or CLIP.npz per
    line, relative to the manifest's folder, ``#`` comments), a GLOB (the shell may have
    expanded it already) or a clip; ``ValueError`` for a spec that names none."""
    found = []
    for spec in specs:
        p = Path(spec)
        if p.is_file() and p.suffix.lower() in (".txt", ".list", ".manifest"):
            lines = [ln.split("#", 1)[0].strip() for ln in p.read_text().splitlines()]
            some = [str(p.parent / ln) if not Path(ln).is_absolute() else ln for ln in lines if ln]
        else:
            some = sorted(globmod.glob(spec))
        if not some:
            raise ValueError(f"{spec}: no clips (a manifest of MESHES, one per line, a glob or a clip)")
        found += some
    return found


def output_of(clip: str, folder: Path) -> Path:
    p = Path(clip.rstrip("/"))
    return folder / f"{p.stem if p.is_file() else p.name}.gvs"


def done(path: Path) -> bool:
    """Whether ``path`` is a complete .gvs file (a previous run's)."""
    try:
        return path.is_file() and GvsFile(path, unpack_source=False).complete
    except (FormatError, OSError):
        return False


def encode(clip: str, args) -> tuple[bytes, int, int, float]:
    """One task: the clip's bytes, frames, vertices and seconds (quiet: a worker has no console)."""
    from geovideo.player.commands import encode_bytes

    t0 = time.perf_counter()
    data, frames, vertices = encode_bytes(clip, argparse.Namespace(**{**vars(args), "quiet": True}))
    return data, frames, vertices, time.perf_counter() - t0


def run(args) -> int:
    """The batch: encode what is not done yet, report each clip as it ends; 1 if any failed."""
    from geovideo.player.commands import written

    folder = Path(args.output)
    folder.mkdir(parents=True, exist_ok=True)
    items = clips(args.clips)
    outputs = [output_of(c, folder) for c in items]
    same = {o for o in outputs if outputs.count(o) > 1}
    if same:
        raise ValueError(f"two clips would both write {sorted(same)[0]}: rename one")
    todo = [(c, o) for c, o in zip(items, outputs) if not done(o)]
    say = (lambda m: None) if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    say(f"{len(items)} clips, {len(items) - len(todo)} already done, {len(todo)} to encode"
        + (f" on {args.scheduler}" if args.scheduler else ""))  # fmt: skip
    failed = 0
    for k, (clip, out, result) in enumerate(_results(todo, args), 1):
        if isinstance(result, BaseException):
            failed += 1
            say(f"[{k}/{len(todo)}] {clip}: failed: {result}")
            continue
        data, frames, vertices, seconds = result
        with written(out) as f:
            f.write(data)
        say(f"[{k}/{len(todo)}] {clip}: {out} {len(data)} bytes, {bits_per_vertex(len(data), vertices, frames):.3f} "
            f"bpv, {seconds:.1f} s")  # fmt: skip
    say(f"done: {len(todo) - failed} encoded, {failed} failed, {len(items) - len(todo)} skipped")
    return 1 if failed else 0


def _results(todo: list[tuple[str, Path]], args):
    """(clip, output, result or the exception it raised) as each task ends: here in order,
    on a cluster as they complete."""
    if not args.scheduler:
        for clip, out in todo:
            try:
                yield clip, out, encode(clip, args)
            except Exception as e:  # one clip's failure does not stop the others
                yield clip, out, e
        return
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ValueError("--scheduler needs dask.distributed: pip install 'geovideo[cluster]'") from None
    with Client(args.scheduler, timeout=30) as client:
        futures = {}
        for k, (clip, out) in enumerate(todo):
            futures[client.submit(encode, clip, args, key=f"geovideo-encode-{k}-{Path(clip).name}")] = (clip, out)
        for future in as_completed(futures):
            clip, out = futures[future]
            try:
                yield clip, out, future.result()
            except Exception as e:
                yield clip, out, e
