#!/usr/bin/python3
"""Write the C++ smoke-test package of the Debian rosidl check.

usage: gen_smoke.py WS IDL_ROOT

WS/packages.json (from assemble_workspace.py) lists the interface packages; IDL_ROOT/<pkg>
holds what `rosidl translate --to idl` wrote for each. For every message, and every service's
request and response, the expected layout comes from msg_text.py's own reading of the
.msg/.srv text (not from rosidl); it writes WS/src/interfaces_smoke, whose program checks,
against the code rosidl generated:
  * C++: default construction, to_yaml(), the type name trait, constants (values), scalar
    defaults;
  * C: create / copy / are_equal / destroy, scalar defaults after create;
  * C and C++ introspection typesupports: member count, struct size, and per member its name
    (so the order), type id, array kind / size / bound, string bound, nested message type,
    and C member offsets;
  * for services: both introspection service typesupports name the service and point at the
    request / response members.
Exit 1 (with a message) if an interface cannot be read or has no translated .idl.
"""
from __future__ import annotations

import json
import math
import pathlib
import shutil
import sys

from rosidl_pycommon import convert_camel_case_to_lower_case_underscore as snake

import msg_text

HERE = pathlib.Path(__file__).resolve().parent

TYPE_IDS = {
    'bool': 'BOOLEAN', 'byte': 'OCTET', 'char': 'UINT8',
    'float32': 'FLOAT', 'float64': 'DOUBLE',
    'int8': 'INT8', 'uint8': 'UINT8', 'int16': 'INT16', 'uint16': 'UINT16',
    'int32': 'INT32', 'uint32': 'UINT32', 'int64': 'INT64', 'uint64': 'UINT64',
    'string': 'STRING', 'wstring': 'WSTRING',
}
# rosidl gives an empty message this one member, so that C structs are never empty.
PLACEHOLDER = msg_text.Member('structure_needs_at_least_one_member',
                              msg_text.FieldType('uint8'), None, 0)


class SmokeError(Exception):
    """An interface the smoke test cannot cover."""


def c_string(text: str) -> str:
    out = []
    for ch in text:
        if ch in '\\"':
            out.append('\\' + ch)
        elif ' ' <= ch <= '~':
            out.append(ch)
        else:
            out.append(f'\\x{ord(ch):02x}' if ord(ch) < 256 else '?')
    return '"' + ''.join(out) + '"'


def literal(ftype: msg_text.FieldType, text: str) -> str | None:
    """A C/C++ literal for a scalar default / constant, or None if this test does not
    compare that value (wstrings, escapes, non-finite floats)."""
    base = ftype.base
    if base == 'bool':
        low = text.strip().lower()
        return {'true': 'true', '1': 'true', 'false': 'false', '0': 'false'}.get(low)
    if base in ('float32', 'float64'):
        value = float(text)
        return repr(value) if math.isfinite(value) else None
    if base == 'string':
        if len(text) >= 2 and text[0] == text[-1] and text[0] in '"\'':
            text = text[1:-1]
        return None if '\\' in text else c_string(text)
    if base == 'wstring':
        return None
    value = int(text)  # base 10 only, as rosidl reads it
    if base == 'uint64':
        return f'{value}ULL'
    if base == 'int64':
        return f'{value}LL' if value > -2**63 else '(-9223372036854775807LL - 1)'
    return str(value)


def require_idl(idl_root: pathlib.Path, iface: msg_text.Interface):
    """rosidl translate must have written this interface's .idl (the build reads it again).

    The IDL is not parsed here: rosidl_parser's Earley parser costs ~0.5 s a file, and the
    smoke program compares rosidl's generated introspection data with the plain reading,
    which is the same comparison made on rosidl's final output.
    """
    rel = pathlib.Path(iface.subfolder) / f'{iface.name}.idl'
    if not (idl_root / iface.package / rel).is_file():
        raise SmokeError(f'{iface.path}: rosidl translate wrote no {rel}')


def struct_checks(s: msg_text.Struct) -> tuple[str, str, set[str]]:
    """C++ source of one check function, its name, and the headers it needs."""
    pkg, sub, name = s.package, s.subfolder, s.name
    stem = snake(name.rsplit('_', 1)[0] if sub == 'srv' else name)
    cpp, c = f'{pkg}::{sub}::{name}', f'{pkg}__{sub}__{name}'
    fn = f'check_{c}'
    headers = {f'{pkg}/{sub}/{stem}.hpp', f'{pkg}/{sub}/{stem}.h',
               f'{pkg}/{sub}/detail/{stem}__rosidl_typesupport_introspection_cpp.hpp',
               f'{pkg}/{sub}/detail/{stem}__rosidl_typesupport_introspection_c.h'}
    members = s.fields or [PLACEHOLDER]
    n = len(members)
    L = [f'// {s.type_name} ({s.path.name})',
         f'void {fn}()',
         '{',
         f'  const char * TYPE = "{s.type_name}";',
         '  ++smoke::tally().types;',
         f'  {cpp} m;',
         f'  const std::string yaml = {pkg}::{sub}::to_yaml(m);',
         '  CHECK(!yaml.empty());',
         f'  CHECK(std::string(rosidl_generator_traits::name<{cpp}>()) == "{s.type_name}");',
         f'  CHECK(std::string(rosidl_generator_traits::data_type<{cpp}>()) == "{cpp}");']
    for k in s.constants:
        lit = literal(k.type, k.value)
        if lit is not None:
            L.append(f'  CHECK({cpp}::{k.name} == static_cast<std::decay_t<decltype({cpp}::{k.name})>>({lit}));')
    scalar_defaults = [(f, literal(f.type, f.value)) for f in s.fields
                       if f.value is not None and f.type.array is None and f.type.is_primitive]
    for f, lit in scalar_defaults:
        if lit is not None:
            L.append(f'  CHECK(m.{f.name} == static_cast<decltype(m.{f.name})>({lit}));')
    L += [f'  {c} * a = {c}__create();',
          f'  {c} * b = {c}__create();',
          '  if (CHECK(a != nullptr && b != nullptr)) {',
          f'    CHECK({c}__copy(a, b));',
          f'    CHECK({c}__are_equal(a, b));']
    for f, lit in scalar_defaults:
        if lit is None:
            continue
        if f.type.base == 'string':
            L.append(f'    CHECK(smoke::same(a->{f.name}.data, {lit}));')
        else:
            L.append(f'    CHECK(a->{f.name} == static_cast<decltype(a->{f.name})>({lit}));')
    L += ['  }',
          f'  {c}__destroy(a);',
          f'  {c}__destroy(b);',
          '  const auto * cpp_ts = static_cast<const rosidl_typesupport_introspection_cpp::MessageMembers *>(',
          f'    ROSIDL_TYPESUPPORT_INTERFACE__MESSAGE_SYMBOL_NAME(rosidl_typesupport_introspection_cpp, {pkg}, {sub}, {name})()->data);',
          '  const auto * c_ts = static_cast<const rosidl_typesupport_introspection_c__MessageMembers *>(',
          f'    ROSIDL_TYPESUPPORT_INTERFACE__MESSAGE_SYMBOL_NAME(rosidl_typesupport_introspection_c, {pkg}, {sub}, {name})()->data);',
          f'  CHECK(smoke::same(cpp_ts->message_namespace_, "{pkg}::{sub}") && smoke::same(cpp_ts->message_name_, "{name}"));',
          f'  CHECK(smoke::same(c_ts->message_namespace_, "{pkg}__{sub}") && smoke::same(c_ts->message_name_, "{name}"));',
          f'  CHECK(cpp_ts->size_of_ == sizeof({cpp}));',
          f'  CHECK(c_ts->size_of_ == sizeof({c}));',
          f'  const bool counts_ok = CHECK(cpp_ts->member_count_ == {n}) & CHECK(c_ts->member_count_ == {n});',
          '  if (!counts_ok) {',
          '    return;',
          '  }']
    for i, f in enumerate(members):
        t = f.type
        type_id = 'MESSAGE' if not t.is_primitive else TYPE_IDS[t.base]
        is_array = 'true' if t.array else 'false'
        size = t.array_bound or 0
        upper = 'true' if (t.array == 'sequence' and t.array_bound is not None) else 'false'
        L.append(f'  // member {i}: {f.name}')
        for side, ts, prefix in (('cpp', 'cpp_ts', 'rosidl_typesupport_introspection_cpp::ROS_TYPE_'),
                                 ('c', 'c_ts', 'rosidl_typesupport_introspection_c__ROS_TYPE_')):
            mem = f'{ts}->members_[{i}]'
            L += [f'  CHECK(smoke::same({mem}.name_, "{f.name}"));',
                  f'  CHECK({mem}.type_id_ == {prefix}{type_id});',
                  f'  CHECK({mem}.is_array_ == {is_array} && {mem}.array_size_ == {size}u && {mem}.is_upper_bound_ == {upper});',
                  f'  CHECK({mem}.string_upper_bound_ == {t.string_bound or 0}u);']
            if side == 'c':
                L.append(f'  CHECK({mem}.offset_ == offsetof({c}, {f.name}));')
            if not t.is_primitive:
                mpkg, mname = t.base.split('/')
                ns, members_type = ((f'{mpkg}::msg', 'rosidl_typesupport_introspection_cpp::MessageMembers')
                                    if side == 'cpp' else
                                    (f'{mpkg}__msg', 'rosidl_typesupport_introspection_c__MessageMembers'))
                L += [f'  if (CHECK({mem}.members_ != nullptr && {mem}.members_->data != nullptr)) {{',
                      f'    const auto * nested = static_cast<const {members_type} *>({mem}.members_->data);',
                      f'    CHECK(smoke::same(nested->message_namespace_, "{ns}") && smoke::same(nested->message_name_, "{mname}"));',
                      '  }']
    L.append('}')
    return '\n'.join(L) + '\n', fn, headers


def service_checks(iface: msg_text.Interface) -> tuple[str, str, set[str]]:
    pkg, name = iface.package, iface.name
    stem = snake(name)
    fn = f'check_{pkg}__srv__{name}'
    L = [f'// {pkg}/srv/{name} ({iface.path.name}): the service typesupports',
         f'void {fn}()',
         '{',
         f'  const char * TYPE = "{pkg}/srv/{name}";',
         f'  CHECK(std::string(rosidl_generator_traits::name<{pkg}::srv::{name}>()) == "{pkg}/srv/{name}");',
         '  const auto * cpp_srv = static_cast<const rosidl_typesupport_introspection_cpp::ServiceMembers *>(',
         f'    ROSIDL_TYPESUPPORT_INTERFACE__SERVICE_SYMBOL_NAME(rosidl_typesupport_introspection_cpp, {pkg}, srv, {name})()->data);',
         '  const auto * c_srv = static_cast<const rosidl_typesupport_introspection_c__ServiceMembers *>(',
         f'    ROSIDL_TYPESUPPORT_INTERFACE__SERVICE_SYMBOL_NAME(rosidl_typesupport_introspection_c, {pkg}, srv, {name})()->data);',
         f'  CHECK(smoke::same(cpp_srv->service_namespace_, "{pkg}::srv") && smoke::same(cpp_srv->service_name_, "{name}"));',
         f'  CHECK(smoke::same(c_srv->service_namespace_, "{pkg}__srv") && smoke::same(c_srv->service_name_, "{name}"));']
    for half in ('Request', 'Response'):
        low = half.lower()
        L += [f'  CHECK(cpp_srv->{low}_members_ != nullptr && smoke::same(cpp_srv->{low}_members_->message_name_, "{name}_{half}"));',
              f'  CHECK(c_srv->{low}_members_ != nullptr && smoke::same(c_srv->{low}_members_->message_name_, "{name}_{half}"));']
    L.append('}')
    headers = {f'{pkg}/srv/{stem}.hpp',
               f'{pkg}/srv/detail/{stem}__rosidl_typesupport_introspection_cpp.hpp',
               f'{pkg}/srv/detail/{stem}__rosidl_typesupport_introspection_c.h'}
    return '\n'.join(L) + '\n', fn, headers


def fill(template: str, **values: str) -> str:
    text = (HERE / 'templates' / template).read_text()
    for key, value in values.items():
        text = text.replace(f'@{key}@', value)
    return text


def main() -> int:
    if len(sys.argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    ws, idl_root = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
    packages = json.loads((ws / 'packages.json').read_text())
    out = ws / 'src' / 'interfaces_smoke'
    if out.exists():
        shutil.rmtree(out)
    (out / 'src').mkdir(parents=True)
    shutil.copyfile(HERE / 'templates' / 'smoke_check.hpp', out / 'src' / 'smoke_check.hpp')
    try:
        sources, all_fns, n_structs = [], [], 0
        for entry in packages:
            pkg = entry['name']
            interfaces = msg_text.read_package(pkg, pathlib.Path(entry['folder']))
            bodies, fns, headers = [], [], set()
            for iface in interfaces:
                require_idl(idl_root, iface)
                for s in iface.structs:
                    body, fn, h = struct_checks(s)
                    bodies.append(body)
                    fns.append(fn)
                    headers |= h
                    n_structs += 1
                if iface.subfolder == 'srv':
                    body, fn, h = service_checks(iface)
                    bodies.append(body)
                    fns.append(fn)
                    headers |= h
            text = ('// Generated by tests/debian_rosidl/gen_smoke.py; do not edit.\n'
                    '#include <cstddef>\n#include <string>\n#include <type_traits>\n'
                    '#include <rosidl_typesupport_interface/macros.h>\n'
                    '#include <rosidl_typesupport_introspection_c/field_types.h>\n'
                    '#include <rosidl_typesupport_introspection_c/message_introspection.h>\n'
                    '#include <rosidl_typesupport_introspection_c/service_introspection.h>\n'
                    '#include <rosidl_typesupport_introspection_cpp/field_types.hpp>\n'
                    '#include <rosidl_typesupport_introspection_cpp/message_introspection.hpp>\n'
                    '#include <rosidl_typesupport_introspection_cpp/service_introspection.hpp>\n'
                    + ''.join(f'#include <{h}>\n' for h in sorted(headers))
                    + '#include "smoke_check.hpp"\n\n'
                    + '\n'.join(bodies))
            (out / 'src' / f'smoke_{pkg}.cpp').write_text(text)
            sources.append(f'smoke_{pkg}.cpp')
            all_fns += fns
        main_cpp = ('// Generated by tests/debian_rosidl/gen_smoke.py; do not edit.\n'
                    '#include <cstdio>\n#include "smoke_check.hpp"\n\n'
                    'smoke::Tally & smoke::tally()\n{\n  static Tally t;\n  return t;\n}\n\n'
                    + ''.join(f'void {fn}();\n' for fn in all_fns)
                    + '\nint main()\n{\n'
                    + ''.join(f'  {fn}();\n' for fn in all_fns)
                    + '  const smoke::Tally & t = smoke::tally();\n'
                    '  std::printf("smoke: %lu message types, %lu checks, %lu failed\\n", t.types, t.checks, t.failures);\n'
                    '  return t.failures == 0 && t.types > 0 ? 0 : 1;\n}\n')
        (out / 'src' / 'main.cpp').write_text(main_cpp)
        sources.append('main.cpp')
    except (SmokeError, msg_text.MsgTextError) as err:
        print(f'error: {err}', file=sys.stderr)
        return 1

    names = [e['name'] for e in packages]
    (out / 'package.xml').write_text(fill(
        'smoke_package.xml.in', DEPENDS=''.join(f'  <depend>{p}</depend>\n' for p in names)))
    (out / 'CMakeLists.txt').write_text(fill(
        'smoke_CMakeLists.txt.in',
        FIND_PACKAGES=''.join(f'find_package({p} REQUIRED)\n' for p in names),
        SOURCES='\n'.join(f'  src/{s}' for s in sources),
        LIBRARIES='\n'.join(f'  {p}::{p}__rosidl_{part}' for p in names
                            for part in ('generator_c', 'generator_cpp',
                                         'typesupport_introspection_c', 'typesupport_introspection_cpp'))))
    print(f'  interfaces_smoke: {n_structs} message types from {len(names)} packages, '
          f'{len(sources) - 1} sources')
    return 0


if __name__ == '__main__':
    sys.exit(main())
