//! Generates the Rust source of `agent_driver_interfaces` from a [`Registry`].
//!
//! The output only relies on items the interfaces crate defines at its root
//! (`RosMessage`, `RosService`, `TypeInfo`, `sample`, `dynamic`) and on `serde` /
//! `serde_big_array`, so the generator itself stays free of those dependencies.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use crate::{ArrayKind, BaseType, CodegenError, Field, Literal, MessageSpec, Primitive, Registry};

const RUST_KEYWORDS: &[&str] = &[
    "as", "async", "await", "box", "break", "const", "continue", "dyn", "else", "enum", "extern",
    "false", "fn", "for", "gen", "if", "impl", "in", "let", "loop", "macro", "match", "mod",
    "move", "mut", "pub", "ref", "return", "static", "struct", "trait", "true", "try", "type",
    "unsafe", "use", "where", "while", "yield", "abstract", "become", "do", "final", "override",
    "priv", "typeof", "unsized", "virtual",
];
// These cannot be raw identifiers; they get a trailing underscore and a serde rename.
const NON_RAW_KEYWORDS: &[&str] = &["self", "super", "crate"];

fn field_ident(name: &str) -> (String, Option<&str>) {
    if NON_RAW_KEYWORDS.contains(&name) {
        (format!("{name}_"), Some(name))
    } else if RUST_KEYWORDS.contains(&name) {
        (format!("r#{name}"), None)
    } else {
        (name.to_string(), None)
    }
}

/// Rust struct name of a message spec: `SetBool_Request` becomes `SetBoolRequest`.
fn struct_name(spec_name: &str) -> String {
    spec_name.replace('_', "")
}

fn primitive_rust(p: Primitive) -> &'static str {
    match p {
        Primitive::Bool => "bool",
        Primitive::Byte | Primitive::Char | Primitive::Uint8 => "u8",
        Primitive::Int8 => "i8",
        Primitive::Int16 => "i16",
        Primitive::Uint16 => "u16",
        Primitive::Int32 => "i32",
        Primitive::Uint32 => "u32",
        Primitive::Int64 => "i64",
        Primitive::Uint64 => "u64",
        Primitive::Float32 => "f32",
        Primitive::Float64 => "f64",
        Primitive::String | Primitive::WString => "::std::string::String",
    }
}

fn base_rust(base: &BaseType) -> String {
    match base {
        BaseType::Primitive { primitive, .. } => primitive_rust(*primitive).to_string(),
        BaseType::Message { package, name } => format!("crate::{package}::msg::{name}"),
    }
}

fn field_rust_type(field: &Field) -> String {
    let base = base_rust(&field.ty.base);
    match field.ty.array {
        ArrayKind::None => base,
        ArrayKind::Unbounded | ArrayKind::Bounded(_) => format!("::std::vec::Vec<{base}>"),
        ArrayKind::Fixed(n) => format!("[{base}; {n}]"),
    }
}

fn scalar_literal_rust(p: Primitive, lit: &Literal) -> String {
    match (p, lit) {
        (_, Literal::Bool(b)) => b.to_string(),
        (Primitive::String | Primitive::WString, Literal::Str(s)) => {
            format!("::std::string::String::from({s:?})")
        }
        (Primitive::Float32, Literal::Float(t)) => {
            format!("{:?}_f32", t.parse::<f64>().unwrap_or_default())
        }
        (Primitive::Float64, Literal::Float(t)) => {
            format!("{:?}_f64", t.parse::<f64>().unwrap_or_default())
        }
        (Primitive::Float32, Literal::Int(v)) => format!("{v}.0_f32"),
        (Primitive::Float64, Literal::Int(v)) => format!("{v}.0_f64"),
        (p, Literal::Int(v)) => format!("{v}_{}", primitive_rust(p)),
        (_, other) => format!("{other:?}"),
    }
}

fn const_literal_rust(p: Primitive, lit: &Literal) -> String {
    match (p, lit) {
        (Primitive::String | Primitive::WString, Literal::Str(s)) => format!("{s:?}"),
        _ => scalar_literal_rust(p, lit),
    }
}

fn default_expr(field: &Field) -> String {
    let primitive = match &field.ty.base {
        BaseType::Primitive { primitive, .. } => Some(*primitive),
        BaseType::Message { .. } => None,
    };
    match (&field.default, primitive, field.ty.array) {
        (Some(Literal::Array(items)), Some(p), ArrayKind::Fixed(_)) => {
            let parts: Vec<String> = items.iter().map(|l| scalar_literal_rust(p, l)).collect();
            format!("[{}]", parts.join(", "))
        }
        (Some(Literal::Array(items)), Some(p), _) => {
            let parts: Vec<String> = items.iter().map(|l| scalar_literal_rust(p, l)).collect();
            format!("::std::vec![{}]", parts.join(", "))
        }
        (Some(lit), Some(p), ArrayKind::None) => scalar_literal_rust(p, lit),
        (_, _, ArrayKind::Fixed(_)) => {
            "::core::array::from_fn(|_| ::core::default::Default::default())".to_string()
        }
        _ => "::core::default::Default::default()".to_string(),
    }
}

fn sample_expr(field: &Field, index: usize) -> String {
    let elem_ty = base_rust(&field.ty.base);
    let one = |k: &str| match &field.ty.base {
        BaseType::Primitive { primitive, .. } => format!(
            "<{} as crate::sample::SamplePrimitive>::sample({k}, {index})",
            primitive_rust(*primitive)
        ),
        BaseType::Message { .. } => format!("<{elem_ty} as crate::sample::Sample>::sample({k})"),
    };
    match field.ty.array {
        ArrayKind::None => one(&format!("k.wrapping_add({})", index + 1)),
        ArrayKind::Fixed(_) => format!(
            "::core::array::from_fn(|j| {})",
            one(&format!("k.wrapping_add(j as u32 + {})", index + 1))
        ),
        ArrayKind::Unbounded => format!(
            "(0..crate::sample::sequence_len(k, {index}, usize::MAX)).map(|j| {}).collect()",
            one(&format!("k.wrapping_add(j as u32 + {})", index + 1))
        ),
        ArrayKind::Bounded(n) => format!(
            "(0..crate::sample::sequence_len(k, {index}, {n})).map(|j| {}).collect()",
            one(&format!("k.wrapping_add(j as u32 + {})", index + 1))
        ),
    }
}

fn doc_lines(text: &str) -> Vec<String> {
    // The definition's leading comment block becomes the struct's doc comment.
    text.lines()
        .take_while(|l| l.trim_start().starts_with('#') || l.trim().is_empty())
        .filter_map(|l| l.trim_start().strip_prefix('#'))
        .map(|l| l.trim_end().to_string())
        .collect()
}

fn emit_struct(
    out: &mut String,
    registry: &Registry,
    spec: &MessageSpec,
    kind: &str,
) -> Result<(), CodegenError> {
    let name = struct_name(&spec.name);
    let type_name = format!("{}/{}/{}", spec.package, kind, spec.name);
    let docs = doc_lines(&spec.text);
    writeln!(out, "/// `{type_name}`").ok();
    if !docs.is_empty() {
        writeln!(out, "///").ok();
        for line in docs {
            writeln!(out, "///{line}").ok();
        }
    }
    writeln!(
        out,
        "#[derive(Debug, Clone, PartialEq, ::serde::Serialize, ::serde::Deserialize)]"
    )
    .ok();
    writeln!(out, "pub struct {name} {{").ok();
    if spec.fields.is_empty() {
        writeln!(
            out,
            "    /// ROS 2 gives empty messages one dummy byte on the wire.\n    pub structure_needs_at_least_one_member: u8,"
        )
        .ok();
    }
    for field in &spec.fields {
        let (ident, rename) = field_ident(&field.name);
        writeln!(out, "    /// `{} {}`", field.ty, field.name).ok();
        if let Some(r) = rename {
            writeln!(out, "    #[serde(rename = {r:?})]").ok();
        }
        if matches!(field.ty.array, ArrayKind::Fixed(n) if n > 32) {
            writeln!(out, "    #[serde(with = \"::serde_big_array::BigArray\")]").ok();
        }
        writeln!(out, "    pub {ident}: {},", field_rust_type(field)).ok();
    }
    writeln!(out, "}}\n").ok();

    // Default honours the definition's default values.
    writeln!(out, "impl ::core::default::Default for {name} {{").ok();
    writeln!(out, "    fn default() -> Self {{\n        Self {{").ok();
    if spec.fields.is_empty() {
        writeln!(out, "            structure_needs_at_least_one_member: 0,").ok();
    }
    for field in &spec.fields {
        let (ident, _) = field_ident(&field.name);
        writeln!(out, "            {ident}: {},", default_expr(field)).ok();
    }
    writeln!(out, "        }}\n    }}\n}}\n").ok();

    if !spec.constants.is_empty() {
        writeln!(out, "impl {name} {{").ok();
        for c in &spec.constants {
            let ty = match c.primitive {
                Primitive::String | Primitive::WString => "&'static str",
                p => primitive_rust(p),
            };
            writeln!(
                out,
                "    /// constant `{} {}`\n    pub const {}: {ty} = {};",
                c.primitive.msg_name(),
                c.name,
                c.name,
                const_literal_rust(c.primitive, &c.value)
            )
            .ok();
        }
        writeln!(out, "}}\n").ok();
    }

    writeln!(out, "impl crate::sample::Sample for {name} {{").ok();
    writeln!(
        out,
        "    #[allow(unused_variables)]\n    fn sample(k: u32) -> Self {{\n        Self {{"
    )
    .ok();
    if spec.fields.is_empty() {
        writeln!(out, "            structure_needs_at_least_one_member: 0,").ok();
    }
    for (index, field) in spec.fields.iter().enumerate() {
        let (ident, _) = field_ident(&field.name);
        writeln!(out, "            {ident}: {},", sample_expr(field, index)).ok();
    }
    writeln!(out, "        }}\n    }}\n}}\n").ok();

    let dds = format!("{}::{}::dds_::{}_", spec.package, kind, spec.name);
    let definition = registry.definition_text(spec);
    writeln!(out, "impl crate::RosMessage for {name} {{").ok();
    writeln!(out, "    const PACKAGE: &'static str = {:?};", spec.package).ok();
    writeln!(out, "    const NAME: &'static str = {:?};", spec.name).ok();
    writeln!(out, "    const TYPE_NAME: &'static str = {type_name:?};").ok();
    writeln!(out, "    const DDS_TYPE_NAME: &'static str = {dds:?};").ok();
    writeln!(out, "    const DEFINITION: &'static str = {definition:?};").ok();
    writeln!(out, "}}\n").ok();
    Ok(())
}

/// Generates the whole module tree: one `pub mod <package> { pub mod msg; pub mod srv; }`
/// per package, plus the `TYPES` table and dynamic dispatch by type name.
pub fn generate_rust(registry: &Registry) -> Result<String, CodegenError> {
    registry.validate()?;
    // package -> (messages, services)
    let mut packages: BTreeMap<&str, (Vec<&MessageSpec>, Vec<&crate::ServiceSpec>)> =
        BTreeMap::new();
    for spec in registry.messages.values() {
        packages.entry(&spec.package).or_default().0.push(spec);
    }
    for spec in registry.services.values() {
        packages.entry(&spec.package).or_default().1.push(spec);
    }

    let mut out = String::new();
    out.push_str(
        "// @generated by agent_driver_codegen from the .msg/.srv files. Do not edit.\n\n",
    );
    // (type name, rust path, dds name) of every message type, services' halves included.
    let mut table: Vec<(String, String)> = Vec::new();
    for (package, (messages, services)) in &packages {
        writeln!(out, "/// Interfaces of the ROS package `{package}`.").ok();
        writeln!(out, "pub mod {package} {{").ok();
        if !messages.is_empty() {
            writeln!(out, "/// Messages of `{package}`.\npub mod msg {{\n").ok();
            for spec in messages {
                emit_struct(&mut out, registry, spec, "msg")?;
                table.push((
                    format!("{package}/msg/{}", spec.name),
                    format!("crate::{package}::msg::{}", struct_name(&spec.name)),
                ));
            }
            writeln!(out, "}}\n").ok();
        }
        if !services.is_empty() {
            writeln!(out, "/// Services of `{package}`.\npub mod srv {{\n").ok();
            for srv in services {
                emit_struct(&mut out, registry, &srv.request, "srv")?;
                emit_struct(&mut out, registry, &srv.response, "srv")?;
                let name = &srv.name;
                writeln!(
                    out,
                    "/// The service `{package}/srv/{name}`.\n#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]\npub struct {name};\n"
                )
                .ok();
                writeln!(out, "impl crate::RosService for {name} {{").ok();
                writeln!(out, "    type Request = {name}Request;").ok();
                writeln!(out, "    type Response = {name}Response;").ok();
                writeln!(out, "    const PACKAGE: &'static str = {package:?};").ok();
                writeln!(out, "    const NAME: &'static str = {name:?};").ok();
                writeln!(
                    out,
                    "    const TYPE_NAME: &'static str = \"{package}/srv/{name}\";"
                )
                .ok();
                writeln!(out, "}}\n").ok();
                for (half, suffix) in [(&srv.request, "Request"), (&srv.response, "Response")] {
                    table.push((
                        format!("{package}/srv/{}", half.name),
                        format!("crate::{package}::srv::{name}{suffix}"),
                    ));
                }
            }
            writeln!(out, "}}\n").ok();
        }
        writeln!(out, "}}\n").ok();
    }

    writeln!(
        out,
        "/// Every message type (services' request and response included), by package.\npub static TYPES: &[crate::TypeInfo] = &["
    )
    .ok();
    for (type_name, path) in &table {
        writeln!(
            out,
            "    crate::TypeInfo {{ type_name: {type_name:?}, dds_type_name: <{path} as crate::RosMessage>::DDS_TYPE_NAME, definition: <{path} as crate::RosMessage>::DEFINITION, vtable: crate::dynamic::VTable::of::<{path}>() }},"
        )
        .ok();
    }
    writeln!(out, "];").ok();
    Ok(out)
}
