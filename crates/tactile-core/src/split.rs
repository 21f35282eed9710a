//! Split names, what each means, and which pair a command uses by default.
//!
//! The builder (`tactile_dataset::build`) writes these masks; training and evaluation choose among
//! them through [`Protocol`] and [`Dataset::default_splits`]. Held-out whole trials
//! ([`Protocol::Trial`]) is the default everywhere; the paper's per-sample splits
//! ([`Protocol::Paper`]) remain for reproducing its tables, but samples of one trial share its
//! pose and sensor offsets, so a model can score on them by recognising the trial.

use std::fmt;

use crate::dataset::{DatasetFileError, Result};
use crate::{Dataset, Task};

/// The name that selects every sample of a dataset ([`Dataset::split`]): for scoring a model
/// on a fresh corpus, none of which it was trained on.
pub const ALL_SAMPLES: &str = "all";

/// A split the builder writes. Each `*_train` / `*_test` pair is disjoint and covers the
/// dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Split {
    /// The paper's training split.
    Train,
    /// The paper's test split: whole trials per object (object task), random 10 % of the
    /// samples (properties).
    Test,
    /// The paper's transfer split (properties): random half of the samples.
    TransferTrain,
    TransferTest,
    /// Whole trials held out (both tasks; for the object task the same masks as
    /// `train`/`test`).
    TrialTrain,
    TrialTest,
    /// Whole objects held out (properties).
    ObjectTrain,
    ObjectTest,
    /// The trials of one hand held out (datasets with two or more hands).
    HandTrain,
    HandTest,
}

impl Split {
    pub const ALL: [Split; 10] = [
        Split::Train,
        Split::Test,
        Split::TransferTrain,
        Split::TransferTest,
        Split::TrialTrain,
        Split::TrialTest,
        Split::ObjectTrain,
        Split::ObjectTest,
        Split::HandTrain,
        Split::HandTest,
    ];

    /// The name in the dataset file (`split.<name>`) and on the command line.
    pub const fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Test => "test",
            Split::TransferTrain => "transfer_train",
            Split::TransferTest => "transfer_test",
            Split::TrialTrain => "trial_train",
            Split::TrialTest => "trial_test",
            Split::ObjectTrain => "object_train",
            Split::ObjectTest => "object_test",
            Split::HandTrain => "hand_train",
            Split::HandTest => "hand_test",
        }
    }

    pub fn parse(name: &str) -> Option<Split> {
        Split::ALL.into_iter().find(|s| s.name() == name)
    }

    /// What the split holds, in a few words, for a dataset of `task`.
    pub fn describe(self, task: Task) -> &'static str {
        match (self, task) {
            (Split::Train, Task::Object) => "the paper's training trials",
            (Split::Test, Task::Object) => "whole trials held out per object, the paper's",
            (Split::Train, Task::Properties) => "random 90 % of the samples, the paper's",
            (Split::Test, Task::Properties) => {
                "random 10 % of the samples, the paper's (shares trials with train)"
            }
            (Split::TransferTrain, _) => "random half of the samples, the paper's",
            (Split::TransferTest, _) => {
                "the other random half of the samples, the paper's (shares trials with transfer_train)"
            }
            (Split::TrialTrain, _) => "all but the held-out trials",
            (Split::TrialTest, _) => "whole trials held out",
            (Split::ObjectTrain, _) => "all but the held-out objects",
            (Split::ObjectTest, _) => "whole objects held out",
            (Split::HandTrain, _) => "all but the held-out hand",
            (Split::HandTest, _) => "one hand's trials held out",
        }
    }

    /// The training half of a held-out split, or the held-out half of a training split.
    pub fn partner(self) -> Split {
        match self {
            Split::Train => Split::Test,
            Split::Test => Split::Train,
            Split::TransferTrain => Split::TransferTest,
            Split::TransferTest => Split::TransferTrain,
            Split::TrialTrain => Split::TrialTest,
            Split::TrialTest => Split::TrialTrain,
            Split::ObjectTrain => Split::ObjectTest,
            Split::ObjectTest => Split::ObjectTrain,
            Split::HandTrain => Split::HandTest,
            Split::HandTest => Split::HandTrain,
        }
    }
}

impl fmt::Display for Split {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Which train / held-out pair a command uses when no split is named.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Protocol {
    /// Whole trials held out: `trial_train` / `trial_test` (the default).
    #[default]
    Trial,
    /// The paper's: `train` / `test`, or `transfer_train` / `transfer_test` for a model
    /// fine-tuned by transfer. For reproducing the paper's tables.
    Paper,
}

impl Protocol {
    pub fn as_str(self) -> &'static str {
        match self {
            Protocol::Trial => "trial",
            Protocol::Paper => "paper",
        }
    }

    pub fn parse(s: &str) -> Option<Protocol> {
        match s {
            "trial" => Some(Protocol::Trial),
            "paper" => Some(Protocol::Paper),
            _ => None,
        }
    }

    /// The (train, held-out) pair; `transfer`: for a model fine-tuned by transfer.
    pub fn splits(self, transfer: bool) -> (Split, Split) {
        match (self, transfer) {
            (Protocol::Trial, _) => (Split::TrialTrain, Split::TrialTest),
            (Protocol::Paper, false) => (Split::Train, Split::Test),
            (Protocol::Paper, true) => (Split::TransferTrain, Split::TransferTest),
        }
    }
}

impl fmt::Display for Protocol {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The pair [`Dataset::default_splits`] chose.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SplitChoice {
    pub train: Split,
    pub heldout: Split,
    /// Set when the protocol's pair is missing or empty in the dataset (a file built before
    /// `trial_*` existed for its task, or too few trials to hold one out) and the paper's pair
    /// was taken instead: why, in words, for a warning line.
    pub fallback: Option<String>,
}

impl SplitChoice {
    /// The samples of the training and of the held-out split in `data`; an error when `data`
    /// lacks either.
    pub fn samples(&self, data: &Dataset) -> Result<(Vec<usize>, Vec<usize>)> {
        Ok((
            data.split(self.train.name())?,
            data.split(self.heldout.name())?,
        ))
    }
}

impl Dataset {
    /// The train / held-out pair of `protocol` for this dataset; `transfer`: for a model
    /// fine-tuned by transfer. When the protocol is [`Protocol::Trial`] and the dataset has
    /// no (or an empty) `trial_train` / `trial_test`, the paper's pair, with
    /// [`SplitChoice::fallback`] saying so.
    pub fn default_splits(&self, protocol: Protocol, transfer: bool) -> SplitChoice {
        let (train, heldout) = protocol.splits(transfer);
        let usable = |s: Split| self.splits.get(s.name()).is_some_and(|m| m.contains(&true));
        if protocol == Protocol::Trial && !(usable(train) && usable(heldout)) {
            let (ptrain, pheld) = Protocol::Paper.splits(transfer);
            let why = if self.splits.contains_key(heldout.name()) {
                "is empty (too few trials to hold one out)"
            } else {
                "is missing (a dataset file from before it was built)"
            };
            return SplitChoice {
                train: ptrain,
                heldout: pheld,
                fallback: Some(format!(
                    "split {heldout} or {train} {why}; using the paper's {ptrain}/{pheld} ({})",
                    pheld.describe(self.task)
                )),
            };
        }
        SplitChoice {
            train,
            heldout,
            fallback: None,
        }
    }

    /// The names of the dataset's splits, in the file's (alphabetical) order.
    pub fn split_names(&self) -> Vec<&str> {
        self.splits.keys().map(String::as_str).collect()
    }

    /// Indices of the samples in split `name` ([`ALL_SAMPLES`]: every sample); an error
    /// listing the dataset's splits when it has no such split.
    pub fn split(&self, name: &str) -> Result<Vec<usize>> {
        if name == ALL_SAMPLES && !self.splits.contains_key(name) {
            return Ok((0..self.len()).collect());
        }
        let Some(m) = self.splits.get(name) else {
            return Err(DatasetFileError::UnknownSplit {
                name: name.to_string(),
                known: format!(
                    "{}; or {ALL_SAMPLES}, every sample",
                    self.split_names().join(", ")
                ),
            });
        };
        Ok((0..m.len()).filter(|&i| m[i]).collect())
    }

    /// What split `name` holds, in words (a few words for the builder's splits; "a split of
    /// this dataset" for others).
    pub fn describe_split(&self, name: &str) -> &'static str {
        if name == ALL_SAMPLES && !self.splits.contains_key(name) {
            return "every sample, for a fresh corpus none of which was trained on";
        }
        Split::parse(name).map_or("a split of this dataset", |s| s.describe(self.task))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_back_and_pair_up() {
        for s in Split::ALL {
            assert_eq!(Split::parse(s.name()), Some(s));
            assert_eq!(s.partner().partner(), s);
            assert_ne!(s, s.partner());
            for task in [Task::Object, Task::Properties] {
                assert!(!s.describe(task).is_empty());
            }
        }
        assert_eq!(Split::parse("valid"), None);
        assert_eq!(Split::parse(ALL_SAMPLES), None);
        assert_eq!(
            Split::TrialTest.describe(Task::Object),
            "whole trials held out"
        );
        assert_eq!(
            Protocol::Paper.splits(true),
            (Split::TransferTrain, Split::TransferTest)
        );
        assert_eq!(
            Protocol::Trial.splits(true),
            (Split::TrialTrain, Split::TrialTest)
        );
        assert_eq!(Protocol::parse("paper"), Some(Protocol::Paper));
        assert_eq!(Protocol::default(), Protocol::Trial);
    }
}
