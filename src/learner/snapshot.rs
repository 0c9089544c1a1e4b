//! The critic snapshot a learner publishes for the augmenter: its critics,
//! target critics, the policy of the TD target and (IQL) the value
//! network, with their checkpoint bytes. What the augmenter computes from
//! it, Eq. 3's MC-dropout variance, is in [`crate::augment::uncertainty`].

use crate::error::Result;
use crate::nn::Mlp;
use crate::replay::Normalizer;

use super::policy::Policy;

/// The networks an augmenter uses, published by the learner.
#[derive(Debug, Clone)]
pub struct CriticSnapshot {
    /// Increases with every publication (1 for the first).
    pub version: u64,
    pub critic1: Mlp,
    pub critic2: Mlp,
    pub target_critic1: Mlp,
    pub target_critic2: Mlp,
    /// `π'(s')` of the TD target (the learner's target or acting policy).
    pub next_policy: Policy,
    /// A learner whose TD target is `r + γ·V(s')` (IQL) publishes its value
    /// network here: the target's MC-dropout variance is then that of `V`
    /// on `s'`, and `next_policy` and the target critics are not used for it.
    pub target_value: Option<Mlp>,
    pub normalizer: Normalizer,
    pub gamma: f64,
}

impl CriticSnapshot {
    fn nets_mut(&mut self) -> Vec<(&'static str, &mut Mlp)> {
        let mut v: Vec<(&'static str, &mut Mlp)> = vec![
            ("critic1", &mut self.critic1),
            ("critic2", &mut self.critic2),
            ("target_critic1", &mut self.target_critic1),
            ("target_critic2", &mut self.target_critic2),
        ];
        v.extend(self.next_policy.nets_mut());
        if let Some(value) = &mut self.target_value {
            v.push(("target_value", value));
        }
        v
    }

    /// Every network of the snapshot and its version as safetensors bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let mut me = self.clone();
        let mut ck = crate::nn::Checkpoint::new();
        for (name, net) in me.nets_mut() {
            ck.push_net(name, net);
        }
        ck.metadata.insert("version".into(), self.version.to_string());
        ck.to_bytes(std::path::Path::new("snapshot"))
    }

    /// A snapshot saved by [`CriticSnapshot::to_bytes`], rebuilt on
    /// `template` (a snapshot of the same learner, which supplies the
    /// structure, normaliser and γ); `origin` names the file in errors.
    pub fn from_bytes(mut template: CriticSnapshot, bytes: &[u8], origin: &std::path::Path) -> Result<CriticSnapshot> {
        let ck = crate::nn::Checkpoint::from_bytes(bytes, origin)?;
        for (name, net) in template.nets_mut() {
            net.load_named(name, &ck)?;
        }
        template.version = ck.meta_parse("version")?;
        Ok(template)
    }
}
