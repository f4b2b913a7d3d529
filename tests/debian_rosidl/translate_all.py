#!/usr/bin/python3
"""Run rosidl's translate (`.msg`/`.srv` -> `.idl`) over several packages in one process.

usage: translate_all.py OUT_ROOT NAME=DIR [NAME=DIR ...]

Calls the API behind `rosidl translate --to idl` (rosidl_cli.command.translate.api), i.e.
rosidl_adapter's parser and IDL writer, once per package; one Python start instead of one
per package keeps this stage short. When a package fails, its files are retried one by one so
that every rejected file is reported, each with rosidl's own error message. Writes
OUT_ROOT/NAME/{msg,srv}/*.idl; exit 1 if any file was rejected. rosidl's progress lines go
to stdout, this script's report (and rosidl's error context) to stderr.
"""
from __future__ import annotations

import contextlib
import io
import pathlib
import sys

from rosidl_cli.command.translate.api import translate


def run(name: str, folder: pathlib.Path, files: list[str], out: pathlib.Path,
        quiet: bool = False) -> str | None:
    """Translate files (relative to folder); None on success, else rosidl's message.

    rosidl prints an "Error processing ..." context line to stderr before raising; `quiet`
    hides it (for the whole-package attempt, which is retried file by file). sys.stdout is
    never swapped: empy, rosidl's template engine, keeps a proxy there and breaks if it is.
    """
    hidden = io.StringIO()
    try:
        with contextlib.redirect_stderr(hidden) if quiet else contextlib.nullcontext():
            translate(package_name=name, interface_files=[f'{folder}:{f}' for f in files],
                      output_format='idl', output_path=out)
    except Exception as err:  # rosidl raises many types; each one means "rejected"
        return f'{type(err).__name__}: {err}'
    return None


def report(line: str):
    print(line, file=sys.stderr, flush=True)


def main() -> int:
    if len(sys.argv) < 3:
        print(__doc__, file=sys.stderr)
        return 2
    out_root = pathlib.Path(sys.argv[1])
    total, rejected = 0, []
    for spec in sys.argv[2:]:
        name, _, folder = spec.partition('=')
        folder_path = pathlib.Path(folder)
        files = sorted(p.relative_to(folder_path).as_posix()
                       for pattern in ('msg/*.msg', 'srv/*.srv') for p in folder_path.glob(pattern))
        actions = sorted(folder_path.glob('action/*.action'))
        if actions:
            # rosidl would need action_msgs and unique_identifier_msgs stand-ins; not done
            rejected += [f'{name}/{p.relative_to(folder_path)}' for p in actions]
            report(f'  {name}: .action files are not covered by this check')
        if not files:
            rejected.append(f'{name}: no .msg/.srv files')
            continue
        if run(name, folder_path, files, out_root / name, quiet=True) is None:
            total += len(files)
            continue
        for f in files:
            error = run(name, folder_path, [f], out_root / name)
            if error is None:
                total += 1
            else:
                rejected.append(f'{name}/{f}')
                report(f'  rosidl rejects {name}/{f}:')
                for line in error.splitlines():
                    report(f'      {line}')
    report(f'  {total} files translated' + (f', {len(rejected)} rejected' if rejected else ''))
    if rejected:
        report('  rejected: ' + ' '.join(rejected))
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
