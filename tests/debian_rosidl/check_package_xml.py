#!/usr/bin/python3
"""Check that folders are ROS 2 interface packages colcon and rosidl can build.

usage: check_package_xml.py PACKAGE_DIR...

For each folder: package.xml names the package like its folder, refers to the format 3 XSD
(so `ament_xmllint`, run beside this script, validates against the schema), parses and
validates with catkin_pkg without warnings, is format 3 with build type ament_cmake, is a
member of rosidl_interface_packages, build-depends on rosidl_default_generators and
exec-depends on rosidl_default_runtime; CMakeLists.txt calls rosidl_generate_interfaces and,
unless it globs, lists every .msg/.srv file of the folder. Prints one line per package;
exit 1 if any check failed.
"""
from __future__ import annotations

import pathlib
import re
import sys

from catkin_pkg.package import InvalidPackage, parse_package

import msg_text

XSD = 'package_format3.xsd'


def problems(folder: pathlib.Path) -> tuple[str, list[str]]:
    xml = folder / 'package.xml'
    if not xml.is_file():
        return folder.name, ['no package.xml']
    found = []
    text = xml.read_text(encoding='utf-8')
    if not re.search(r'<\?xml-model\s+href="[^"]*' + re.escape(XSD), text):
        found.append(f'package.xml lacks the <?xml-model href=".../{XSD}" ...?> line, '
                     'so ament_xmllint cannot validate it against the schema')
    warnings: list[str] = []
    try:
        pkg = parse_package(str(xml), warnings=warnings)
        pkg.validate(warnings=warnings)
    except InvalidPackage as err:
        return folder.name, found + [f'catkin_pkg: {err}']
    found += [f'catkin_pkg warning: {w}' for w in warnings]
    if pkg.name != folder.name:
        found.append(f'package name {pkg.name!r} differs from its folder name {folder.name!r}')
    if pkg.package_format != 3:
        found.append(f'package format {pkg.package_format}, want 3')
    if pkg.get_build_type() != 'ament_cmake':
        found.append(f'build type {pkg.get_build_type()!r}, want ament_cmake')
    if 'rosidl_interface_packages' not in [g.name for g in pkg.member_of_groups]:
        found.append('missing <member_of_group>rosidl_interface_packages</member_of_group>')
    if 'rosidl_default_generators' not in [d.name for d in pkg.buildtool_depends + pkg.build_depends]:
        found.append('missing <buildtool_depend>rosidl_default_generators</buildtool_depend>')
    if 'rosidl_default_runtime' not in [d.name for d in pkg.exec_depends]:
        found.append('missing <exec_depend>rosidl_default_runtime</exec_depend>')
    cmake = folder / 'CMakeLists.txt'
    if not cmake.is_file():
        found.append('no CMakeLists.txt')
    else:
        ctext = cmake.read_text(encoding='utf-8')
        if 'rosidl_generate_interfaces' not in ctext:
            found.append('CMakeLists.txt does not call rosidl_generate_interfaces')
        if 'GLOB' not in ctext:
            for path in msg_text.interface_files(folder):
                rel = path.relative_to(folder).as_posix()
                if rel not in ctext:
                    found.append(f'CMakeLists.txt does not list {rel}, so it would not be built')
    return pkg.name, found


def main() -> int:
    if len(sys.argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    failed = 0
    for arg in sys.argv[1:]:
        name, found = problems(pathlib.Path(arg))
        if found:
            failed += 1
            print(f'  {name}: FAILED')
            for p in found:
                print(f'    - {p}')
        else:
            print(f'  {name}: ok')
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
