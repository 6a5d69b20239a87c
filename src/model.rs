//! Which model a centre of mass comes from: the subject's identified SESC or a literature
//! (anthropometric) table.
//!
//! [`Model`] is the one type the socket protocol, the command line, the daemon's state machine
//! and the reports name models with; [`Table`] is the one list of tables. Adding a table is a
//! variant of [`Table`] plus its entry in [`Table::ALL`]; every match over tables and models is
//! exhaustive (no `_ =>` arm), so the compiler points at the rest (its name and description
//! here, its fractions in `literature`).
//!
//! Names (the protocol's `set_model` and `com`/`state` messages, `--model` on the command line,
//! the `model` column of the reports): `sesc`, `winter`, `deleva`, `deleva-male`,
//! `deleva-female`.

use crate::recording::Sex;

/// An anthropometric table. A table published in a male and a female version carries the
/// version's sex; `None` is "the version for the subject's sex", resolved by [`Table::for_sex`]
/// once the subject's sex is known.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Table {
    /// Winter's table (Dempster's data): one version for everyone.
    Winter,
    /// de Leva 1996 (male and female versions).
    DeLeva(Option<Sex>),
}

impl Table {
    /// Every table and version, in the order the command line lists them.
    pub const ALL: [Table; 4] = [
        Table::Winter,
        Table::DeLeva(None),
        Table::DeLeva(Some(Sex::Male)),
        Table::DeLeva(Some(Sex::Female)),
    ];

    /// The name on the command line and in reports (`winter`, `deleva`, `deleva-male`, …).
    pub fn name(self) -> &'static str {
        match self {
            Table::Winter => "winter",
            Table::DeLeva(None) => "deleva",
            Table::DeLeva(Some(Sex::Male)) => "deleva-male",
            Table::DeLeva(Some(Sex::Female)) => "deleva-female",
        }
    }

    /// One line for `--help`.
    pub fn description(self) -> &'static str {
        match self {
            Table::Winter => "Winter's table (Dempster's data)",
            Table::DeLeva(None) => {
                "de Leva's table for the subject's sex (from the recording's header)"
            }
            Table::DeLeva(Some(Sex::Male)) => "de Leva's male table",
            Table::DeLeva(Some(Sex::Female)) => "de Leva's female table",
        }
    }

    pub fn from_name(name: &str) -> Option<Table> {
        Table::ALL.into_iter().find(|t| t.name() == name)
    }

    /// The table without its version (`deleva-female` → `deleva`).
    pub fn generic(self) -> Table {
        match self {
            Table::Winter => Table::Winter,
            Table::DeLeva(_) => Table::DeLeva(None),
        }
    }

    /// The version for a subject of sex `sex`: a table asked for without a version takes the
    /// subject's; a given version, or a table with one version, stays as it is.
    pub fn for_sex(self, sex: Option<Sex>) -> Table {
        match self {
            Table::Winter => Table::Winter,
            Table::DeLeva(None) => Table::DeLeva(sex),
            Table::DeLeva(Some(s)) => Table::DeLeva(Some(s)),
        }
    }

    /// The table has versions by sex and none is chosen yet.
    pub fn needs_sex(self) -> bool {
        match self {
            Table::Winter => false,
            Table::DeLeva(sex) => sex.is_none(),
        }
    }

    /// The table places the head and hands by the subject's height.
    pub fn needs_height(self) -> bool {
        match self {
            Table::Winter => false,
            Table::DeLeva(_) => true,
        }
    }

    /// The versions of this table by sex (empty for a table with one version).
    pub fn versions(self) -> impl Iterator<Item = Table> {
        Table::ALL
            .into_iter()
            .filter(move |t| t.generic() == self.generic() && !t.needs_sex() && *t != t.generic())
    }
}

/// Which model a centre of mass comes from.
///
/// Serialised (socket protocol v1) as its name, [`Model::name`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(into = "&'static str", try_from = "String")]
pub enum Model {
    /// The subject's identified SESC.
    Sesc,
    /// A literature table, with the segment lengths measured on the subject's skeleton.
    Literature(Table),
}

impl Model {
    /// Winter's table: the literature model that needs nothing but a skeleton.
    pub const WINTER: Model = Model::Literature(Table::Winter);

    pub fn name(self) -> &'static str {
        match self {
            Model::Sesc => "sesc",
            Model::Literature(t) => t.name(),
        }
    }

    /// Every model: the SESC, then every table and version.
    pub fn all() -> impl Iterator<Item = Model> {
        std::iter::once(Model::Sesc).chain(Table::ALL.into_iter().map(Model::Literature))
    }

    pub fn from_name(name: &str) -> Option<Model> {
        Model::all().find(|m| m.name() == name)
    }

    /// A model a client may ask the daemon for: the daemon chooses a table's version for the
    /// subject's sex itself, so only tables without a version are asked for.
    pub fn is_generic(self) -> bool {
        match self {
            Model::Sesc => true,
            Model::Literature(t) => t == t.generic(),
        }
    }

    pub fn is_literature(self) -> bool {
        match self {
            Model::Sesc => false,
            Model::Literature(_) => true,
        }
    }
}

impl From<Model> for &'static str {
    fn from(m: Model) -> &'static str {
        m.name()
    }
}

impl TryFrom<String> for Model {
    type Error = String;

    fn try_from(name: String) -> Result<Model, String> {
        Model::from_name(&name).ok_or_else(|| {
            let names: Vec<&str> = Model::all().map(Model::name).collect();
            format!("unknown model \"{name}\"; models are {}", names.join(", "))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_read_back() {
        let names: Vec<&str> = Model::all().map(Model::name).collect();
        assert_eq!(
            names,
            ["sesc", "winter", "deleva", "deleva-male", "deleva-female"]
        );
        for m in Model::all() {
            assert_eq!(Model::from_name(m.name()), Some(m));
            let json = serde_json::to_string(&m).unwrap();
            assert_eq!(json, format!("\"{}\"", m.name()));
            assert_eq!(serde_json::from_str::<Model>(&json).unwrap(), m);
        }
        assert!(serde_json::from_str::<Model>("\"magic\"").is_err());
        let generic: Vec<&str> = Model::all()
            .filter(|m| m.is_generic())
            .map(Model::name)
            .collect();
        assert_eq!(generic, ["sesc", "winter", "deleva"]);
    }

    #[test]
    fn versions_by_sex() {
        let d = Table::DeLeva(None);
        assert!(d.needs_sex() && !d.for_sex(Some(Sex::Female)).needs_sex());
        assert_eq!(d.for_sex(Some(Sex::Female)).name(), "deleva-female");
        assert_eq!(
            Table::DeLeva(Some(Sex::Male))
                .for_sex(Some(Sex::Female))
                .name(),
            "deleva-male"
        );
        assert_eq!(Table::Winter.for_sex(Some(Sex::Female)), Table::Winter);
        let v: Vec<&str> = d.versions().map(Table::name).collect();
        assert_eq!(v, ["deleva-male", "deleva-female"]);
        assert_eq!(Table::Winter.versions().count(), 0);
        assert_eq!(Table::DeLeva(Some(Sex::Male)).generic(), d);
    }
}
