#!/usr/bin/python3
"""Assemble the temporary colcon workspace of the Debian rosidl check.

usage: assemble_workspace.py --repo ROOT --pkg DIR --src WS/src [--all-vendor] [--only NAME]

Copies into WS/src: the two shims (rosidl_default_generators / _runtime), the interface
package under test (DIR, unmodified), the vendored packages that ship their own build files
(e.g. autoware_*), and, for each vendored standard package they need (transitively), a copy
of its `.msg`/`.srv` files plus a package.xml / CMakeLists.txt written from
templates/vendor_*.in. `msgs/vendor` itself carries COLCON_IGNORE, so nothing is built in place.

Before writing anything it checks every field type that names a message: the message must
exist, and its package must be a declared dependency. It writes WS/src/../packages.json
(name, role, folder) for gen_smoke.py and prints one line per package. With --only NAME it
runs the same checks but (re)writes only that package, for rebuilding in a built workspace.
Exit 1 on an error.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import shutil
import sys

from catkin_pkg.package import parse_package

import msg_text

HERE = pathlib.Path(__file__).resolve().parent
# Names provided by Debian or by the shims, never looked up under msgs/vendor.
TOOLING = {'ament_cmake', 'rosidl_default_generators', 'rosidl_default_runtime'}


class AssembleError(Exception):
    """A package the workspace needs is missing or inconsistent."""


def declared_deps(package_xml: pathlib.Path) -> set[str]:
    pkg = parse_package(str(package_xml))
    deps = pkg.build_depends + pkg.buildtool_depends + pkg.build_export_depends + pkg.exec_depends
    return {d.name for d in deps}


class Source:
    """An interface package found in the repository."""

    def __init__(self, name: str, folder: pathlib.Path, role: str):
        self.name, self.folder, self.role = name, folder, role
        self.interfaces = msg_text.read_package(name, folder)
        xml = folder / 'package.xml'
        self.has_build_files = xml.is_file()
        if self.has_build_files:
            self.deps = declared_deps(xml) - TOOLING
        else:
            self.deps = msg_text.referenced_packages(self.interfaces)

    def message_names(self) -> set[str]:
        return {i.name for i in self.interfaces if i.subfolder == 'msg'}


def find_sources(repo: pathlib.Path, pkg_dir: pathlib.Path) -> tuple[Source, dict[str, Source]]:
    main_name = parse_package(str(pkg_dir / 'package.xml')).name
    main = Source(main_name, pkg_dir, 'under test')
    vendor = {}
    vendor_root = repo / 'msgs' / 'vendor'
    for folder in sorted(p for p in vendor_root.iterdir() if p.is_dir()):
        if not msg_text.interface_files(folder):
            continue
        own = (folder / 'package.xml').is_file()
        role = 'vendored (own build files)' if own else 'vendored (generated build files)'
        vendor[folder.name] = Source(folder.name, folder, role)
    if main_name in vendor:
        raise AssembleError(f'package {main_name} is both under test and vendored')
    return main, vendor


def select(main: Source, vendor: dict[str, Source], all_vendor: bool) -> list[Source]:
    """The package under test, vendored packages with their own build files, and the
    dependency closure of those; everything vendored with --all-vendor."""
    wanted = [main] + [s for s in vendor.values() if s.has_build_files]
    if all_vendor:
        wanted = [main] + list(vendor.values())
    chosen: dict[str, Source] = {}
    todo = list(wanted)
    while todo:
        src = todo.pop()
        if src.name in chosen:
            continue
        chosen[src.name] = src
        for dep in sorted(src.deps):
            if dep not in vendor and dep != main.name:
                raise AssembleError(f'{src.name} depends on {dep}, which is neither vendored '
                                    'under msgs/vendor nor a tool package')
            if dep in vendor:
                todo.append(vendor[dep])
    # dependency order, so the printed list reads bottom-up
    ordered, done = [], set()

    def visit(src: Source, stack: tuple[str, ...]):
        if src.name in done:
            return
        if src.name in stack:
            raise AssembleError('dependency cycle: ' + ' -> '.join(stack + (src.name,)))
        for dep in sorted(src.deps):
            if dep in chosen:
                visit(chosen[dep], stack + (src.name,))
        done.add(src.name)
        ordered.append(src)

    for src in sorted(chosen.values(), key=lambda s: s.name):
        visit(src, ())
    return ordered


def check_references(chosen: list[Source]) -> list[str]:
    """Every `pkg/Name` field type names an existing message of a declared dependency."""
    by_name = {s.name: s for s in chosen}
    errors = []
    for src in chosen:
        for iface in src.interfaces:
            for struct in iface.structs:
                for member in struct.fields:
                    pkg = member.type.package
                    if pkg is None:
                        continue
                    where = f'{iface.path.relative_to(src.folder.parent)}:{member.line}'
                    msg_name = member.type.base.split('/')[1]
                    if pkg != src.name and pkg not in src.deps:
                        errors.append(f'{where}: field {member.name!r} uses {member.type.base}, '
                                      f'but {src.name}/package.xml does not depend on {pkg}')
                    elif pkg not in by_name:
                        errors.append(f'{where}: field {member.name!r} uses unknown package {pkg}')
                    elif msg_name not in by_name[pkg].message_names():
                        errors.append(f'{where}: field {member.name!r} uses {member.type.base}, '
                                      f'which is not a message of {pkg}')
    return errors


def fill(template: str, **values: str) -> str:
    text = (HERE / 'templates' / template).read_text()
    for key, value in values.items():
        text = text.replace(f'@{key}@', value)
    return text


def write_vendor_package(src: Source, dest: pathlib.Path):
    files = [p.relative_to(src.folder).as_posix() for p in msg_text.interface_files(src.folder)]
    for rel in files:
        (dest / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src.folder / rel, dest / rel)
    deps = sorted(src.deps)
    (dest / 'package.xml').write_text(fill(
        'vendor_package.xml.in', NAME=src.name,
        DEPENDS=''.join(f'\n  <depend>{d}</depend>' for d in deps) + ('\n' if deps else '')))
    (dest / 'CMakeLists.txt').write_text(fill(
        'vendor_CMakeLists.txt.in', NAME=src.name,
        FIND_PACKAGES=''.join(f'find_package({d} REQUIRED)\n' for d in deps),
        FILES='\n'.join(f'  "{f}"' for f in files),
        DEPENDENCIES=f'  DEPENDENCIES {" ".join(deps)}\n' if deps else ''))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    ap.add_argument('--repo', required=True, type=pathlib.Path)
    ap.add_argument('--pkg', required=True, type=pathlib.Path)
    ap.add_argument('--src', required=True, type=pathlib.Path)
    ap.add_argument('--all-vendor', action='store_true')
    ap.add_argument('--only', metavar='NAME', help='write only this package')
    args = ap.parse_args()
    try:
        main_src, vendor = find_sources(args.repo.resolve(), args.pkg.resolve())
        chosen = select(main_src, vendor, args.all_vendor)
        errors = check_references(chosen)
        if errors:
            raise AssembleError('\n'.join(errors))
    except (AssembleError, msg_text.MsgTextError) as err:
        print(f'error: {err}', file=sys.stderr)
        return 1

    args.src.mkdir(parents=True, exist_ok=True)
    if args.only is None:
        for shim in sorted((HERE / 'shims').iterdir()):
            shutil.copytree(shim, args.src / shim.name)
            print(f'  {shim.name:<28} shim (tests/debian_rosidl/shims)')
    listing = []
    for src in chosen:
        dest = args.src / src.name
        listing.append({'name': src.name, 'role': src.role, 'folder': str(dest),
                        'source': str(src.folder)})
        if args.only is not None and src.name != args.only:
            continue
        if dest.exists():
            shutil.rmtree(dest)
        if src.has_build_files:
            # copied unmodified; copytree keeps whatever else the package holds
            skip = shutil.ignore_patterns('COLCON_IGNORE', 'build', 'install', 'log')
            shutil.copytree(src.folder, dest, ignore=skip)
        else:
            write_vendor_package(src, dest)
        n = sum(len(i.structs) for i in src.interfaces)
        print(f'  {src.name:<28} {src.role}: {len(src.interfaces)} files, {n} message types')
    (args.src.parent / 'packages.json').write_text(json.dumps(listing, indent=1))
    unused = sorted(set(vendor) - {s.name for s in chosen})
    if unused and args.only is None:
        print(f'  not built (not needed; --all-vendor builds them): {", ".join(unused)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
