//! What lets a restarted stage carry on where it stopped: the ledger of what each input has
//! taken ([`ledger`]), a source's progress ([`resume`]), and a journal of a stage's inputs to
//! replay into it ([`journal`]).

pub mod journal;
pub mod ledger;
pub mod resume;
