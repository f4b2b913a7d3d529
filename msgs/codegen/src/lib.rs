//! Reads ROS 2 interface packages (`.msg` / `.srv`) and generates, from that single
//! source of truth, the Rust types of `agent_driver_interfaces` and the `ros2msg`
//! schema text that rosbag2 / MCAP files carry.
//!
//! ```no_run
//! let mut registry = agent_driver_codegen::Registry::default();
//! registry.load_package("std_msgs", "msgs/vendor/std_msgs".as_ref()).unwrap();
//! registry.validate().unwrap();
//! let rust_source = agent_driver_codegen::generate_rust(&registry).unwrap();
//! # let _ = rust_source;
//! ```

pub mod parse;
mod rust_gen;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

pub use parse::{
    parse_message, parse_service, ArrayKind, BaseType, Constant, Field, FieldType, Literal,
    MessageSpec, Primitive, ServiceSpec,
};
pub use rust_gen::generate_rust;

/// Everything that can go wrong while reading definitions or generating code.
#[derive(Debug, thiserror::Error)]
pub enum CodegenError {
    /// A definition file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// the file or folder
        path: PathBuf,
        /// the cause
        source: std::io::Error,
    },
    /// A definition is malformed.
    #[error("{file}:{line}: {message}")]
    Parse {
        /// the file
        file: String,
        /// 1-based line number
        line: usize,
        /// what is wrong
        message: String,
    },
    /// A field refers to a type that no loaded package defines.
    #[error("{owner}: field `{field}` uses unknown type `{ty}`")]
    UnknownType {
        /// `pkg/Type` that holds the field
        owner: String,
        /// the field
        field: String,
        /// the missing type
        ty: String,
    },
    /// Something the generator does not support (e.g. `wstring`).
    #[error("{owner}: {message}")]
    Unsupported {
        /// `pkg/Type`
        owner: String,
        /// what is not supported
        message: String,
    },
}

/// All loaded packages, keyed by `(package, name)`.
#[derive(Debug, Default, Clone)]
pub struct Registry {
    /// message definitions
    pub messages: BTreeMap<(String, String), MessageSpec>,
    /// service definitions
    pub services: BTreeMap<(String, String), ServiceSpec>,
    /// every file read, for build-script rerun triggers
    pub files: Vec<PathBuf>,
}

fn read_dir_sorted(dir: &Path, ext: &str) -> Result<Vec<PathBuf>, CodegenError> {
    if !dir.exists() {
        return Ok(Vec::new());
    }
    let entries = std::fs::read_dir(dir).map_err(|source| CodegenError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut files = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|source| CodegenError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let path = entry.path();
        if path.extension().and_then(|e| e.to_str()) == Some(ext) {
            files.push(path);
        }
    }
    files.sort();
    Ok(files)
}

fn read_text(path: &Path) -> Result<String, CodegenError> {
    std::fs::read_to_string(path).map_err(|source| CodegenError::Io {
        path: path.to_path_buf(),
        source,
    })
}

impl Registry {
    /// Loads `msg/*.msg` and `srv/*.srv` of one package folder.
    pub fn load_package(&mut self, package: &str, dir: &Path) -> Result<(), CodegenError> {
        for path in read_dir_sorted(&dir.join("msg"), "msg")? {
            let text = read_text(&path)?;
            let name = file_stem(&path);
            let spec = parse_message(&path.display().to_string(), package, &name, &text, 1)?;
            self.messages
                .insert((package.to_string(), name.to_string()), spec);
            self.files.push(path);
        }
        for path in read_dir_sorted(&dir.join("srv"), "srv")? {
            let text = read_text(&path)?;
            let name = file_stem(&path);
            let spec = parse_service(&path.display().to_string(), package, &name, &text)?;
            self.services
                .insert((package.to_string(), name.to_string()), spec);
            self.files.push(path);
        }
        Ok(())
    }

    /// Loads every package folder directly under `root` (folder name = package name).
    pub fn load_packages_under(&mut self, root: &Path) -> Result<(), CodegenError> {
        let entries = std::fs::read_dir(root).map_err(|source| CodegenError::Io {
            path: root.to_path_buf(),
            source,
        })?;
        let mut dirs: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_dir())
            .collect();
        dirs.sort();
        for dir in dirs {
            let package = file_stem(&dir);
            self.load_package(&package, &dir)?;
        }
        Ok(())
    }

    /// Checks that every nested type is defined and that no unsupported type is used.
    pub fn validate(&self) -> Result<(), CodegenError> {
        for spec in self.all_message_specs() {
            let owner = format!("{}/{}", spec.package, spec.name);
            for field in &spec.fields {
                match &field.ty.base {
                    BaseType::Message { package, name } => {
                        if !self.messages.contains_key(&(package.clone(), name.clone())) {
                            return Err(CodegenError::UnknownType {
                                owner,
                                field: field.name.clone(),
                                ty: format!("{package}/{name}"),
                            });
                        }
                    }
                    BaseType::Primitive {
                        primitive: Primitive::WString,
                        ..
                    } => {
                        return Err(CodegenError::Unsupported {
                            owner,
                            message: format!("field `{}`: wstring is not supported", field.name),
                        })
                    }
                    BaseType::Primitive { .. } => {}
                }
            }
        }
        Ok(())
    }

    /// Messages first, then each service's request and response.
    pub fn all_message_specs(&self) -> impl Iterator<Item = &MessageSpec> {
        self.messages.values().chain(
            self.services
                .values()
                .flat_map(|s| [&s.request, &s.response]),
        )
    }

    /// The `ros2msg` schema text of a message as rosbag2 stores it: the type's own text,
    /// then each nested type once, depth first in field order, after a line of 80 `=`
    /// and `MSG: pkg/Type`.
    pub fn definition_text(&self, spec: &MessageSpec) -> String {
        let mut out = block_text(&spec.text);
        let mut seen = BTreeSet::new();
        self.append_dependencies(spec, &mut seen, &mut out);
        out
    }

    fn append_dependencies(
        &self,
        spec: &MessageSpec,
        seen: &mut BTreeSet<(String, String)>,
        out: &mut String,
    ) {
        for field in &spec.fields {
            if let BaseType::Message { package, name } = &field.ty.base {
                let key = (package.clone(), name.clone());
                if !seen.insert(key.clone()) {
                    continue;
                }
                if let Some(dep) = self.messages.get(&key) {
                    out.push_str(&"=".repeat(80));
                    out.push_str(&format!("\nMSG: {package}/{name}\n"));
                    out.push_str(&block_text(&dep.text));
                    self.append_dependencies(dep, seen, out);
                }
            }
        }
    }
}

/// One block of schema text: trailing blank lines removed, ending in exactly one newline.
fn block_text(text: &str) -> String {
    let trimmed = text.trim_end();
    if trimmed.is_empty() {
        String::new()
    } else {
        format!("{trimmed}\n")
    }
}

fn file_stem(path: &Path) -> String {
    path.file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or_default()
        .to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn registry(files: &[(&str, &str, &str)]) -> Registry {
        let mut r = Registry::default();
        for (pkg, name, text) in files {
            let spec = parse_message("x", pkg, name, text, 1).unwrap();
            r.messages.insert((pkg.to_string(), name.to_string()), spec);
        }
        r
    }

    #[test]
    fn definition_lists_each_dependency_once_depth_first() {
        let r = registry(&[
            ("a", "Root", "# top\nb/Mid m1\nb/Leaf l\nb/Mid m2\n\n"),
            ("b", "Mid", "b/Leaf leaf\n"),
            ("b", "Leaf", "int32 x\n"),
        ]);
        let root = &r.messages[&("a".into(), "Root".into())];
        let sep = "=".repeat(80);
        assert_eq!(
            r.definition_text(root),
            format!(
                "# top\nb/Mid m1\nb/Leaf l\nb/Mid m2\n{sep}\nMSG: b/Mid\nb/Leaf leaf\n{sep}\nMSG: b/Leaf\nint32 x\n"
            )
        );
    }

    #[test]
    fn validate_reports_unknown_nested_types() {
        let r = registry(&[("a", "Root", "b/Missing m\n")]);
        let err = r.validate().unwrap_err().to_string();
        assert!(err.contains("a/Root") && err.contains("b/Missing"), "{err}");
    }
}
