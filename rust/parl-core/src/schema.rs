//! The action schema: vocabulary, concept categories and verbs with typed argument slots.
//!
//! It enumerates every abstract action as `max_tokens` word ids (`[verb, concepts of argument 1
//! in category order, ...]`, padded with id 0 = `<pad>`), including combinations never seen in
//! training, and turns goal patterns (arguments with open categories) into the set of actions
//! that satisfy them. The order of enumeration is the contract shared with the Python package:
//! verbs in schema order, then the product over slots and categories, last category fastest.

use std::collections::HashMap;

use serde::Deserialize;

use crate::error::{Error, Result};

/// The padding word, id 0.
pub const PAD: &str = "<pad>";

#[derive(Debug, Clone, Deserialize)]
struct CategoryJson {
    name: String,
    values: Vec<String>,
}

#[derive(Debug, Clone, Deserialize)]
struct SlotEntryJson {
    category: String,
    values: Vec<String>,
}

#[derive(Debug, Clone, Deserialize)]
struct VerbJson {
    name: String,
    slots: Vec<Vec<SlotEntryJson>>,
}

#[derive(Debug, Clone, Deserialize)]
struct SchemaJson {
    vocabulary: Vec<String>,
    categories: Vec<CategoryJson>,
    verbs: Vec<VerbJson>,
    max_tokens: usize,
}

/// One category of an argument slot: the category index and the word ids it allows.
#[derive(Debug, Clone, PartialEq)]
pub struct SlotCategory {
    pub category: usize,
    pub values: Vec<i64>,
}

/// A verb: its word id and, per argument slot, the categories the slot takes.
#[derive(Debug, Clone, PartialEq)]
pub struct Verb {
    pub name: String,
    pub word: i64,
    pub slots: Vec<Vec<SlotCategory>>,
}

/// A goal: a verb and, per argument, the concept words it requires. An argument that names fewer
/// concepts than its slot has categories leaves the others open, so the goal is a pattern.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GoalPattern {
    pub verb: String,
    pub args: Vec<Vec<String>>,
}

impl GoalPattern {
    /// A goal from words: `GoalPattern::new("pick-up", &[&["red", "key"]])`.
    pub fn new(verb: &str, args: &[&[&str]]) -> Self {
        Self {
            verb: verb.to_string(),
            args: args
                .iter()
                .map(|a| a.iter().map(|w| w.to_string()).collect())
                .collect(),
        }
    }
}

/// The schema and its enumerated action space.
#[derive(Debug, Clone)]
pub struct ActionSchema {
    vocabulary: Vec<String>,
    word_ids: HashMap<String, i64>,
    categories: Vec<(String, Vec<i64>)>,
    category_of: HashMap<i64, usize>,
    verbs: Vec<Verb>,
    max_tokens: usize,
    /// `[num_actions * max_tokens]` token ids, row-major.
    tokens: Vec<i64>,
}

impl ActionSchema {
    /// Parse the schema's JSON form (the `schema` field of a bundle manifest).
    pub fn from_json(text: &str) -> Result<Self> {
        let raw: SchemaJson = serde_json::from_str(text)
            .map_err(|e| Error::Schema(format!("malformed action schema JSON: {e}")))?;
        Self::from_raw(raw)
    }

    /// Parse from an already-decoded JSON value.
    pub fn from_value(value: &serde_json::Value) -> Result<Self> {
        let raw: SchemaJson = serde_json::from_value(value.clone())
            .map_err(|e| Error::Schema(format!("malformed action schema: {e}")))?;
        Self::from_raw(raw)
    }

    fn from_raw(raw: SchemaJson) -> Result<Self> {
        if raw.vocabulary.first().map(String::as_str) != Some(PAD) {
            return Err(Error::Schema(format!(
                "vocabulary must start with {PAD:?} (id 0)"
            )));
        }
        let mut word_ids = HashMap::new();
        for (i, w) in raw.vocabulary.iter().enumerate() {
            if word_ids.insert(w.clone(), i as i64).is_some() {
                return Err(Error::Schema(format!("vocabulary has {w:?} twice")));
            }
        }
        let id = |w: &str, what: &str| -> Result<i64> {
            word_ids
                .get(w)
                .copied()
                .ok_or_else(|| Error::Schema(format!("{what} {w:?} is not in the vocabulary")))
        };
        let mut categories = Vec::new();
        let mut category_of = HashMap::new();
        for (ci, c) in raw.categories.iter().enumerate() {
            let mut values = Vec::new();
            for v in &c.values {
                let wid = id(v, "concept")?;
                if category_of.insert(wid, ci).is_some() {
                    return Err(Error::Schema(format!(
                        "concept {v:?} belongs to two categories"
                    )));
                }
                values.push(wid);
            }
            categories.push((c.name.clone(), values));
        }
        let mut verbs = Vec::new();
        for v in &raw.verbs {
            let word = id(&v.name, "verb")?;
            let mut slots = Vec::new();
            for slot in &v.slots {
                let mut entries = Vec::new();
                for e in slot {
                    let ci = categories
                        .iter()
                        .position(|(n, _)| n == &e.category)
                        .ok_or_else(|| {
                            Error::Schema(format!(
                                "verb {:?} names unknown category {:?}",
                                v.name, e.category
                            ))
                        })?;
                    let mut values = Vec::new();
                    for w in &e.values {
                        let wid = id(w, "concept")?;
                        if category_of.get(&wid) != Some(&ci) {
                            return Err(Error::Schema(format!(
                                "verb {:?}: {w:?} is not a value of category {:?}",
                                v.name, e.category
                            )));
                        }
                        values.push(wid);
                    }
                    if values.is_empty() {
                        return Err(Error::Schema(format!(
                            "verb {:?}: category {:?} allows no values",
                            v.name, e.category
                        )));
                    }
                    entries.push(SlotCategory {
                        category: ci,
                        values,
                    });
                }
                slots.push(entries);
            }
            let len = 1 + slots.iter().map(Vec::len).sum::<usize>();
            if len > raw.max_tokens {
                return Err(Error::Schema(format!(
                    "verb {:?} needs {len} tokens but max_tokens is {}",
                    v.name, raw.max_tokens
                )));
            }
            verbs.push(Verb {
                name: v.name.clone(),
                word,
                slots,
            });
        }
        let mut schema = Self {
            vocabulary: raw.vocabulary,
            word_ids,
            categories,
            category_of,
            verbs,
            max_tokens: raw.max_tokens,
            tokens: Vec::new(),
        };
        schema.tokens = schema.enumerate();
        Ok(schema)
    }

    fn enumerate(&self) -> Vec<i64> {
        let mut out = Vec::new();
        for verb in &self.verbs {
            let columns: Vec<&Vec<i64>> = verb.slots.iter().flatten().map(|c| &c.values).collect();
            let mut idx = vec![0usize; columns.len()];
            'rows: loop {
                out.push(verb.word);
                out.extend(columns.iter().zip(&idx).map(|(c, &i)| c[i]));
                out.extend(std::iter::repeat_n(0, self.max_tokens - 1 - columns.len()));
                // Odometer increment, last column fastest.
                let mut k = columns.len();
                loop {
                    if k == 0 {
                        break 'rows;
                    }
                    k -= 1;
                    idx[k] += 1;
                    if idx[k] < columns[k].len() {
                        continue 'rows;
                    }
                    idx[k] = 0;
                }
            }
        }
        out
    }

    /// Number of enumerated actions.
    pub fn num_actions(&self) -> usize {
        self.tokens.len() / self.max_tokens
    }

    /// Tokens per action (`K`).
    pub fn max_tokens(&self) -> usize {
        self.max_tokens
    }

    /// The vocabulary, id 0 first.
    pub fn vocabulary(&self) -> &[String] {
        &self.vocabulary
    }

    /// The verbs in schema order.
    pub fn verbs(&self) -> &[Verb] {
        &self.verbs
    }

    /// `[num_actions * max_tokens]` token ids of every action, row-major.
    pub fn token_table(&self) -> &[i64] {
        &self.tokens
    }

    /// The token ids of action `index`.
    pub fn tokens(&self, index: usize) -> &[i64] {
        &self.tokens[index * self.max_tokens..(index + 1) * self.max_tokens]
    }

    /// The words of action `index` (verb first, no padding).
    pub fn words(&self, index: usize) -> Vec<&str> {
        self.tokens(index)
            .iter()
            .filter(|&&t| t != 0)
            .map(|&t| self.vocabulary[t as usize].as_str())
            .collect()
    }

    /// Decode token ids to the index of the action they spell.
    pub fn action_index(&self, tokens: &[i64]) -> Result<usize> {
        if tokens.len() != self.max_tokens {
            return Err(Error::Input(format!(
                "an action has {} tokens, got {}",
                self.max_tokens,
                tokens.len()
            )));
        }
        (0..self.num_actions())
            .find(|&i| self.tokens(i) == tokens)
            .ok_or_else(|| Error::Schema(format!("tokens {tokens:?} spell no action")))
    }

    /// `mask[i]` is true when action `i` satisfies the goal pattern.
    pub fn goal_mask(&self, goal: &GoalPattern) -> Result<Vec<bool>> {
        let verb = self
            .verbs
            .iter()
            .find(|v| v.name == goal.verb)
            .ok_or_else(|| self.unknown(&goal.verb, "verb"))?;
        if goal.args.len() != verb.slots.len() {
            return Err(Error::Schema(format!(
                "verb {:?} takes {} argument(s), got {}",
                verb.name,
                verb.slots.len(),
                goal.args.len()
            )));
        }
        // Required word per token column (None = open).
        let mut required: Vec<Option<i64>> = vec![None; self.max_tokens];
        let mut column = 1;
        for (ai, (slot, arg)) in verb.slots.iter().zip(&goal.args).enumerate() {
            for w in arg {
                let wid = *self
                    .word_ids
                    .get(w)
                    .ok_or_else(|| self.unknown(w, "word"))?;
                let cat = self.category_of.get(&wid);
                let pos = slot
                    .iter()
                    .position(|c| Some(&c.category) == cat && c.values.contains(&wid))
                    .ok_or_else(|| {
                        let takes: Vec<&str> = slot
                            .iter()
                            .map(|c| self.categories[c.category].0.as_str())
                            .collect();
                        Error::Schema(format!(
                            "{w:?} cannot fill argument {} of {:?} (it takes {})",
                            ai + 1,
                            verb.name,
                            takes.join(", ")
                        ))
                    })?;
                if required[column + pos].replace(wid).is_some() {
                    return Err(Error::Schema(format!(
                        "argument {} of the goal names two {} concepts",
                        ai + 1,
                        self.categories[slot[pos].category].0
                    )));
                }
            }
            column += slot.len();
        }
        required[0] = Some(verb.word);
        Ok((0..self.num_actions())
            .map(|i| {
                self.tokens(i)
                    .iter()
                    .zip(&required)
                    .all(|(t, r)| r.is_none_or(|r| r == *t))
            })
            .collect())
    }

    fn unknown(&self, word: &str, what: &str) -> Error {
        Error::Schema(format!(
            "unknown {what} {word:?}; known words: {}",
            self.vocabulary[1..].join(", ")
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn babyai_json() -> String {
        let colors = r#"["red","green","blue","purple","yellow","grey"]"#;
        format!(
            r#"{{"vocabulary":["<pad>","pick-up","open","red","green","blue","purple","yellow","grey","key","ball","box","door"],
            "categories":[{{"name":"color","values":{colors}}},{{"name":"type","values":["key","ball","box","door"]}}],
            "verbs":[{{"name":"pick-up","slots":[[{{"category":"color","values":{colors}}},{{"category":"type","values":["key","ball","box"]}}]]}},
                     {{"name":"open","slots":[[{{"category":"color","values":{colors}}},{{"category":"type","values":["door"]}}]]}}],
            "max_tokens":4}}"#
        )
    }

    #[test]
    fn enumerates_every_combination_in_order() {
        let s = ActionSchema::from_json(&babyai_json()).unwrap();
        assert_eq!(s.num_actions(), 24);
        assert_eq!(s.words(0), ["pick-up", "red", "key"]);
        assert_eq!(s.words(1), ["pick-up", "red", "ball"]);
        assert_eq!(s.words(3), ["pick-up", "green", "key"]);
        assert_eq!(s.words(18), ["open", "red", "door"]);
        assert_eq!(s.tokens(0), [1, 3, 9, 0]);
        assert_eq!(s.action_index(&[2, 8, 12, 0]).unwrap(), 23);
    }

    #[test]
    fn goal_patterns_leave_slots_open() {
        let s = ActionSchema::from_json(&babyai_json()).unwrap();
        let m = s
            .goal_mask(&GoalPattern::new("pick-up", &[&["key"]]))
            .unwrap();
        assert_eq!(m.iter().filter(|&&b| b).count(), 6);
        let m = s
            .goal_mask(&GoalPattern::new("pick-up", &[&["key", "red"]]))
            .unwrap();
        assert_eq!(m.iter().position(|&b| b), Some(0));
        assert_eq!(m.iter().filter(|&&b| b).count(), 1);
    }

    #[test]
    fn bad_goals_are_errors() {
        let s = ActionSchema::from_json(&babyai_json()).unwrap();
        let e = s
            .goal_mask(&GoalPattern::new("pick-up", &[&["crimson", "key"]]))
            .unwrap_err();
        assert!(e.to_string().contains("crimson"), "{e}");
        let e = s
            .goal_mask(&GoalPattern::new("pick-up", &[&["red"], &["key"]]))
            .unwrap_err();
        assert!(e.to_string().contains("takes 1 argument"), "{e}");
        let e = s
            .goal_mask(&GoalPattern::new("open", &[&["red", "key"]]))
            .unwrap_err();
        assert!(e.to_string().contains("cannot fill"), "{e}");
        assert!(
            s.goal_mask(&GoalPattern::new("fly", &[&["red"]]))
                .unwrap_err()
                .to_string()
                .contains("unknown verb")
        );
    }

    #[test]
    fn malformed_schemas_are_errors() {
        assert!(ActionSchema::from_json("{").is_err());
        let bad = babyai_json().replace(r#"["<pad>","#, r#"["#);
        assert!(ActionSchema::from_json(&bad).is_err());
    }
}
