//! Channel names: Live Link Face spells ARKit channels in PascalCase (`EyeBlinkLeft`), ARKit in
//! camelCase (`eyeBlinkLeft`). Both map to the bundle's canonical index; any other column (head
//! and eye rotations, custom channels) is kept as pass-through and never changed, but for the eye
//! rotations, which the eyelids' gaze easing scales along with `eyeLook*` (see `engine`).

use std::collections::HashMap;

use super::engine::PipelineError;

/// Canonical index of `name` in `channels`, comparing case-insensitively (PascalCase = camelCase).
pub fn canonical_index(channels: &[String], name: &str) -> Option<usize> {
    channels.iter().position(|c| c.eq_ignore_ascii_case(name.trim()))
}

/// What two columns of an animation may not share: the channel they name, case and the spaces
/// around it aside (`EyeBlinkLeft` and ` eyeblinkleft` are one column twice).
pub fn column_key(name: &str) -> String {
    name.trim().to_ascii_lowercase()
}

/// How an animation's columns relate to the canonical channels.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelMap {
    /// For each column of the animation, its canonical index (None = pass-through column).
    pub column_to_canonical: Vec<Option<usize>>,
    /// For each canonical channel, the column that carries it (None = absent, read as 0).
    pub canonical_to_column: Vec<Option<usize>>,
}

impl ChannelMap {
    /// Maps `names` onto `channels`. A blank name, and two columns naming the same channel, are
    /// refused, naming the column (`names[i]`): neither could be told apart on the way out.
    pub fn new(channels: &[String], names: &[String]) -> Result<ChannelMap, PipelineError> {
        let mut canonical_to_column = vec![None; channels.len()];
        let mut column_to_canonical = Vec::with_capacity(names.len());
        let mut seen: HashMap<String, usize> = HashMap::new();
        for (i, name) in names.iter().enumerate() {
            let key = column_key(name);
            if key.is_empty() {
                return Err(PipelineError::invalid(format!("names[{i}]"), "a column needs a name"));
            }
            if let Some(first) = seen.insert(key, i) {
                return Err(PipelineError::invalid(
                    format!("names[{i}]"),
                    format!("duplicate channel {name:?} (also names[{first}])"),
                ));
            }
            let idx = canonical_index(channels, name);
            if let Some(c) = idx {
                canonical_to_column[c] = Some(i);
            }
            column_to_canonical.push(idx);
        }
        Ok(ChannelMap { column_to_canonical, canonical_to_column })
    }

    /// Number of canonical channels the animation actually carries.
    pub fn mapped(&self) -> usize {
        self.canonical_to_column.iter().filter(|c| c.is_some()).count()
    }
}

/// `eyeBlinkLeft` -> `EyeBlinkLeft`, the Live Link Face spelling.
pub fn to_pascal(name: &str) -> String {
    let mut chars = name.chars();
    match chars.next() {
        Some(c) => c.to_ascii_uppercase().to_string() + chars.as_str(),
        None => String::new(),
    }
}

/// `JawOpen` -> `jawOpen`, the ARKit spelling.
pub fn to_camel(name: &str) -> String {
    let mut chars = name.chars();
    match chars.next() {
        Some(c) => c.to_ascii_lowercase().to_string() + chars.as_str(),
        None => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn channels() -> Vec<String> {
        ["eyeBlinkLeft", "jawOpen", "tongueOut"].map(String::from).to_vec()
    }

    #[test]
    fn pascal_and_camel_map_to_the_same_index() {
        let c = channels();
        assert_eq!(canonical_index(&c, "JawOpen"), Some(1));
        assert_eq!(canonical_index(&c, "jawOpen"), Some(1));
        assert_eq!(canonical_index(&c, "HeadYaw"), None);
    }

    #[test]
    fn unknown_columns_are_pass_through_and_absent_channels_noted() {
        let names = ["HeadYaw", "JawOpen"].map(String::from).to_vec();
        let m = ChannelMap::new(&channels(), &names).unwrap();
        assert_eq!(m.column_to_canonical, vec![None, Some(1)]);
        assert_eq!(m.canonical_to_column, vec![None, Some(1), None]);
        assert_eq!(m.mapped(), 1);
    }

    #[test]
    fn duplicate_names_are_refused_with_the_field() {
        let names = ["jawOpen", "JawOpen"].map(String::from).to_vec();
        let err = ChannelMap::new(&channels(), &names).unwrap_err();
        assert!(matches!(err, PipelineError::Invalid { ref field, .. } if field == "names[1]"));
    }

    #[test]
    fn blank_names_are_refused_with_the_field() {
        for blank in ["", "  "] {
            let names = ["jawOpen", blank].map(String::from).to_vec();
            let err = ChannelMap::new(&channels(), &names).unwrap_err();
            assert!(matches!(err, PipelineError::Invalid { ref field, .. } if field == "names[1]"), "{blank:?}");
        }
    }

    #[test]
    fn to_pascal_capitalises() {
        assert_eq!(to_pascal("eyeBlinkLeft"), "EyeBlinkLeft");
    }

    #[test]
    fn to_camel_lowers_the_first_letter() {
        assert_eq!(to_camel("EyeBlinkLeft"), "eyeBlinkLeft");
        assert_eq!(to_camel(""), "");
    }
}
