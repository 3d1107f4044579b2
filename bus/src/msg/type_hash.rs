//! ROS 2 type hashes (RIHS01, REP 2011) of our message types, from their `.msg` definitions.
//!
//! rmw_zenoh puts the type hash in every data key expression and liveliness token, so a ROS 2 node matches
//! our topics only if we compute it exactly as ROS 2 does (`rosidl_generator_type_description`): the type's
//! description (its fields, each with a type id, array capacity, string capacity and nested type name,
//! default values dropped) and the descriptions of every type it references, sorted by name, written as
//! Python's `json.dumps` writes them with `separators=(', ', ': ')`, hashed with SHA-256. Constants are not
//! fields and do not enter the hash.

use std::collections::{BTreeMap, BTreeSet};

use sha2::{Digest, Sha256};

/// One field as the type description has it.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Field {
    name: String,
    type_id: u8,
    capacity: u64,
    string_capacity: u64,
    /// `pkg/msg/Name` of a nested type, else empty.
    nested: String,
}

/// Why a definition cannot be hashed.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum TypeHashError {
    #[error("no definition of `{0}`")]
    Unknown(String),
    #[error("`{type_name}` line `{line}`: {reason}")]
    Syntax {
        type_name: String,
        line: String,
        reason: String,
    },
}

/// `RIHS01_<sha256 hex>` of `type_name` (`pkg/msg/Name`), reading definitions (`.msg` text by type name) from
/// `definitions`.
pub fn type_hash<'a>(
    type_name: &str,
    definitions: impl Fn(&str) -> Option<&'a str>,
) -> Result<String, TypeHashError> {
    let json = hashable_description(type_name, &definitions)?;
    let digest = Sha256::digest(json.as_bytes());
    let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    Ok(format!("RIHS01_{hex}"))
}

/// Every type `type_name` refers to, directly or through others, sorted by name (`pkg/msg/Name`).
pub fn referenced_types<'a>(
    type_name: &str,
    definitions: impl Fn(&str) -> Option<&'a str>,
) -> Result<Vec<String>, TypeHashError> {
    let top = parse(type_name, &definitions)?;
    Ok(references(&top, &definitions)?.into_keys().collect())
}

/// The fields of every type `fields` refer to, by name.
fn references<'a>(
    fields: &[Field],
    definitions: &impl Fn(&str) -> Option<&'a str>,
) -> Result<BTreeMap<String, Vec<Field>>, TypeHashError> {
    let mut described = BTreeMap::new();
    let mut pending: Vec<String> = fields.iter().map(|f| f.nested.clone()).collect();
    let mut referenced = BTreeSet::new();
    while let Some(name) = pending.pop() {
        if name.is_empty() || !referenced.insert(name.clone()) {
            continue;
        }
        let fields = parse(&name, definitions)?;
        pending.extend(fields.iter().map(|f| f.nested.clone()));
        described.insert(name, fields);
    }
    Ok(described)
}

/// The JSON text that is hashed.
fn hashable_description<'a>(
    type_name: &str,
    definitions: &impl Fn(&str) -> Option<&'a str>,
) -> Result<String, TypeHashError> {
    let top = parse(type_name, definitions)?;
    let described = references(&top, definitions)?;
    let references: Vec<String> = described
        .iter()
        .map(|(name, fields)| individual(name, fields))
        .collect();
    Ok(format!(
        "{{\"type_description\": {}, \"referenced_type_descriptions\": [{}]}}",
        individual(type_name, &top),
        references.join(", ")
    ))
}

fn individual(type_name: &str, fields: &[Field]) -> String {
    let fields: Vec<String> = fields
        .iter()
        .map(|f| {
            format!(
                "{{\"name\": {}, \"type\": {{\"type_id\": {}, \"capacity\": {}, \"string_capacity\": {}, \"nested_type_name\": {}}}}}",
                json_string(&f.name),
                f.type_id,
                f.capacity,
                f.string_capacity,
                json_string(&f.nested)
            )
        })
        .collect();
    format!(
        "{{\"type_name\": {}, \"fields\": [{}]}}",
        json_string(type_name),
        fields.join(", ")
    )
}

/// A JSON string as Python writes it with `ensure_ascii` (our names are plain ASCII identifiers).
fn json_string(s: &str) -> String {
    serde_json::to_string(s).expect("a string serialises")
}

/// The fields of `type_name`'s definition.
fn parse<'a>(
    type_name: &str,
    definitions: &impl Fn(&str) -> Option<&'a str>,
) -> Result<Vec<Field>, TypeHashError> {
    let text =
        definitions(type_name).ok_or_else(|| TypeHashError::Unknown(type_name.to_string()))?;
    let package = type_name.split('/').next().unwrap_or_default();
    let mut fields = Vec::new();
    for raw in text.lines() {
        let line = raw.split('#').next().unwrap_or_default().trim();
        if line.is_empty() {
            continue;
        }
        let error = |reason: &str| TypeHashError::Syntax {
            type_name: type_name.to_string(),
            line: raw.to_string(),
            reason: reason.to_string(),
        };
        let mut words = line.split_whitespace();
        let (Some(ty), Some(name)) = (words.next(), words.next()) else {
            return Err(error("expected a type and a name"));
        };
        if name.contains('=') || words.clone().next().is_some_and(|w| w.starts_with('=')) {
            continue; // a constant, `TYPE NAME=VALUE`
        }
        fields.push(field(ty, name, package).map_err(|reason| error(&reason))?);
    }
    if fields.is_empty() {
        // rosidl gives an empty message one placeholder member.
        fields.push(Field {
            name: "structure_needs_at_least_one_member".into(),
            type_id: 3,
            capacity: 0,
            string_capacity: 0,
            nested: String::new(),
        });
    }
    Ok(fields)
}

/// One `.msg` field: `ty` may carry an array suffix (`[]`, `[N]`, `[<=N]`) and a string bound (`string<=N`).
fn field(ty: &str, name: &str, package: &str) -> Result<Field, String> {
    let (base, offset, capacity) = match ty.find('[') {
        None => (ty, 0, 0),
        Some(i) => {
            let inside = ty[i + 1..]
                .strip_suffix(']')
                .ok_or_else(|| format!("unclosed array in `{ty}`"))?;
            let number = |s: &str| {
                s.parse::<u64>()
                    .map_err(|_| format!("bad array size in `{ty}`"))
            };
            match inside {
                "" => (&ty[..i], 144, 0),
                bounded if bounded.starts_with("<=") => {
                    number(&bounded[2..])?;
                    // rosidl records no capacity for bounded sequences, only for arrays.
                    (&ty[..i], 96, 0)
                }
                fixed => (&ty[..i], 48, number(fixed)?),
            }
        }
    };
    let (value_id, string_capacity, nested) = match base {
        "bool" => (15, 0, String::new()),
        "byte" => (16, 0, String::new()),
        "char" | "uint8" => (3, 0, String::new()),
        "int8" => (2, 0, String::new()),
        "int16" => (4, 0, String::new()),
        "uint16" => (5, 0, String::new()),
        "int32" => (6, 0, String::new()),
        "uint32" => (7, 0, String::new()),
        "int64" => (8, 0, String::new()),
        "uint64" => (9, 0, String::new()),
        "float32" => (10, 0, String::new()),
        "float64" => (11, 0, String::new()),
        "string" => (17, 0, String::new()),
        "wstring" => (18, 0, String::new()),
        bounded if bounded.starts_with("string<=") || bounded.starts_with("wstring<=") => {
            let (id, bound) = match bounded.strip_prefix("string<=") {
                Some(b) => (21, b),
                None => (22, &bounded["wstring<=".len()..]),
            };
            let bound = bound
                .parse()
                .map_err(|_| format!("bad string bound in `{ty}`"))?;
            (id, bound, String::new())
        }
        nested => (1, 0, nested_name(nested, package)?),
    };
    Ok(Field {
        name: name.to_string(),
        type_id: value_id + offset,
        capacity,
        string_capacity,
        nested,
    })
}

/// `pkg/Name` or a same-package `Name` as `pkg/msg/Name`.
fn nested_name(name: &str, package: &str) -> Result<String, String> {
    let valid = |s: &str| !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    match name.split_once('/') {
        Some((pkg, ty)) if valid(pkg) && valid(ty) => Ok(format!("{pkg}/msg/{ty}")),
        None if valid(name) => Ok(format!("{package}/msg/{name}")),
        _ => Err(format!("`{name}` is not a type")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn defs(name: &str) -> Option<&'static str> {
        match name {
            "a/msg/Inner" => Some("int32 x\n"),
            "a/msg/Outer" => Some(
                "uint8 K=3  # a constant\nInner[4] fixed\nb/Other[] many\nstring<=8 label\nfloat64[<=3] few\n",
            ),
            "b/msg/Other" => Some("# nothing but a comment\n"),
            _ => None,
        }
    }

    #[test]
    fn fields_references_and_placeholders_are_described_as_rosidl_does() {
        let json = hashable_description("a/msg/Outer", &defs).unwrap();
        assert_eq!(
            json,
            concat!(
                r#"{"type_description": {"type_name": "a/msg/Outer", "fields": ["#,
                r#"{"name": "fixed", "type": {"type_id": 49, "capacity": 4, "string_capacity": 0, "nested_type_name": "a/msg/Inner"}}, "#,
                r#"{"name": "many", "type": {"type_id": 145, "capacity": 0, "string_capacity": 0, "nested_type_name": "b/msg/Other"}}, "#,
                r#"{"name": "label", "type": {"type_id": 21, "capacity": 0, "string_capacity": 8, "nested_type_name": ""}}, "#,
                r#"{"name": "few", "type": {"type_id": 107, "capacity": 0, "string_capacity": 0, "nested_type_name": ""}}]}, "#,
                r#""referenced_type_descriptions": ["#,
                r#"{"type_name": "a/msg/Inner", "fields": [{"name": "x", "type": {"type_id": 6, "capacity": 0, "string_capacity": 0, "nested_type_name": ""}}]}, "#,
                r#"{"type_name": "b/msg/Other", "fields": [{"name": "structure_needs_at_least_one_member", "type": {"type_id": 3, "capacity": 0, "string_capacity": 0, "nested_type_name": ""}}]}]}"#,
            )
        );
    }

    #[test]
    fn bad_definitions_are_errors() {
        assert_eq!(
            type_hash("a/msg/Missing", defs),
            Err(TypeHashError::Unknown("a/msg/Missing".into()))
        );
        let broken = |_: &str| Some("float64[x] v\n");
        assert!(matches!(
            type_hash("a/msg/B", broken),
            Err(TypeHashError::Syntax { .. })
        ));
        let lonely = |_: &str| Some("float64\n");
        assert!(matches!(
            type_hash("a/msg/B", lonely),
            Err(TypeHashError::Syntax { .. })
        ));
    }
}
