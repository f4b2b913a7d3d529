"""A small, independent reader of ROS 2 `.msg` / `.srv` text.

The Debian check uses it for three things rosidl does not give us directly: the packages a
vendored standard package depends on (to write its package.xml / CMakeLists.txt), a check that
every referenced type exists and is declared as a dependency, and the expected field
names / types / bounds / defaults / constants that the generated C++ smoke test compares with
rosidl's generated introspection data. It is written separately from rosidl's parser on
purpose, so the smoke test compares two readings of the same text. It follows rosidl 3.3's
line rules: a comment starts at the first `#`, a line whose name part holds `=` is a constant.
"""
from __future__ import annotations

import pathlib
import re
from dataclasses import dataclass, field

#: ROS 2 primitive type names (`char` and `byte` are the ROS 1 era aliases rosidl still accepts).
PRIMITIVES = {
    'bool', 'byte', 'char', 'float32', 'float64',
    'int8', 'uint8', 'int16', 'uint16', 'int32', 'uint32', 'int64', 'uint64',
    'string', 'wstring',
}

_ARRAY = re.compile(r'^(?P<base>[^\[\]]+)\[(?P<bound>(<=)?\d*)\]$')
_STRING_BOUND = re.compile(r'^(?P<base>w?string)<=(?P<bound>\d+)$')


class MsgTextError(ValueError):
    """A `.msg` / `.srv` line this reader cannot make sense of."""


@dataclass(frozen=True)
class FieldType:
    """The type of one field or constant, e.g. `string<=32`, `geometry_msgs/Point[]`."""

    #: a primitive name, or `pkg/Name` for a message (same-package names are qualified)
    base: str
    #: upper bound of a bounded (w)string, else None
    string_bound: int | None = None
    #: None for a scalar, 'fixed' for `T[N]`, 'sequence' for `T[]` / `T[<=N]`
    array: str | None = None
    #: N of `T[N]` or `T[<=N]`; None for an unbounded sequence
    array_bound: int | None = None

    @property
    def is_primitive(self) -> bool:
        return self.base in PRIMITIVES

    @property
    def package(self) -> str | None:
        return None if self.is_primitive else self.base.split('/')[0]


@dataclass
class Member:
    """A field (`value` is its default text or None) or a constant (`value` is its text)."""

    name: str
    type: FieldType
    value: str | None
    line: int


@dataclass
class Struct:
    """One message: a `.msg` file, or the request / response half of a `.srv` file."""

    package: str
    subfolder: str  # 'msg' or 'srv'
    name: str       # 'Header', or 'SetBool_Request'
    path: pathlib.Path
    fields: list[Member] = field(default_factory=list)
    constants: list[Member] = field(default_factory=list)

    @property
    def type_name(self) -> str:
        return f'{self.package}/{self.subfolder}/{self.name}'


@dataclass
class Interface:
    """A `.msg` file (one struct) or a `.srv` file (request and response)."""

    package: str
    subfolder: str
    name: str
    path: pathlib.Path
    structs: list[Struct]


def parse_type(text: str, package: str) -> FieldType:
    """Parse a type token; an unqualified message name belongs to `package`."""
    array = bound = None
    m = _ARRAY.match(text)
    if m:
        text = m.group('base')
        b = m.group('bound')
        if b == '':
            array = 'sequence'
        elif b.startswith('<='):
            array, bound = 'sequence', int(b[2:])
        else:
            array, bound = 'fixed', int(b)
    string_bound = None
    m = _STRING_BOUND.match(text)
    if m:
        text, string_bound = m.group('base'), int(m.group('bound'))
    if text not in PRIMITIVES:
        parts = text.split('/')
        if len(parts) == 1:
            text = f'{package}/{text}'
        elif len(parts) == 3 and parts[1] == 'msg':
            text = f'{parts[0]}/{parts[2]}'
        elif len(parts) != 2:
            raise MsgTextError(f'cannot read type {text!r}')
    return FieldType(text, string_bound, array, bound)


def _parse_lines(lines: list[tuple[int, str]], struct: Struct) -> Struct:
    for number, raw in lines:
        line = raw.replace('\t', ' ')
        if '#' in line:
            line = line[:line.index('#')]
        line = line.strip()
        if not line:
            continue
        type_text, _, rest = line.partition(' ')
        rest = rest.strip()
        if not rest:
            raise MsgTextError(f'{struct.path}:{number}: no name after type {type_text!r}')
        try:
            ftype = parse_type(type_text, struct.package)
        except (MsgTextError, ValueError) as err:
            raise MsgTextError(f'{struct.path}:{number}: {err}') from None
        if '=' in rest:
            name, _, value = rest.partition('=')
            struct.constants.append(Member(name.strip(), ftype, value.strip(), number))
        else:
            name, _, default = rest.partition(' ')
            struct.fields.append(Member(name, ftype, default.strip() or None, number))
    return struct


def read_interface(package: str, path: pathlib.Path) -> Interface:
    """Read `pkg/msg/X.msg` or `pkg/srv/X.srv`."""
    path = pathlib.Path(path)
    numbered = list(enumerate(path.read_text(encoding='utf-8').splitlines(), start=1))
    name, kind = path.stem, path.suffix
    if kind == '.msg':
        structs = [_parse_lines(numbered, Struct(package, 'msg', name, path))]
    elif kind == '.srv':
        cut = [i for i, (_, text) in enumerate(numbered) if text.strip() == '---']
        if len(cut) != 1:
            raise MsgTextError(f'{path}: want exactly one "---" line, found {len(cut)}')
        structs = [
            _parse_lines(numbered[:cut[0]], Struct(package, 'srv', f'{name}_Request', path)),
            _parse_lines(numbered[cut[0] + 1:], Struct(package, 'srv', f'{name}_Response', path)),
        ]
    else:
        raise MsgTextError(f'{path}: not a .msg or .srv file')
    return Interface(package, kind[1:], name, path, structs)


def interface_files(package_dir: pathlib.Path) -> list[pathlib.Path]:
    """The `.msg` and `.srv` files of a package folder, sorted (actions are not supported)."""
    package_dir = pathlib.Path(package_dir)
    return sorted(package_dir.glob('msg/*.msg')) + sorted(package_dir.glob('srv/*.srv'))


def read_package(package: str, package_dir: pathlib.Path) -> list[Interface]:
    """Read every interface file of a package folder."""
    return [read_interface(package, p) for p in interface_files(package_dir)]


def referenced_packages(interfaces: list[Interface]) -> set[str]:
    """Packages (other than the interfaces' own) whose messages the interfaces use."""
    found = set()
    for iface in interfaces:
        for struct in iface.structs:
            for member in struct.fields:
                pkg = member.type.package
                if pkg is not None and pkg != iface.package:
                    found.add(pkg)
    return found
