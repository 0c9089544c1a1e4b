//! A learner's checkpointed state by name, as its networks, learned
//! scalars and optimisers lend it out.

use crate::nn::{Adam, Mlp};

/// A learner's trained state by checkpoint name: networks (online and
/// target), learned scalars and optimisers, each list in a fixed order.
#[derive(Default)]
pub struct Parts<'a> {
    pub nets: Vec<(&'static str, &'a mut Mlp)>,
    pub scalars: Vec<(&'static str, &'a mut f32)>,
    pub optimizers: Vec<(&'static str, &'a mut Adam)>,
}
