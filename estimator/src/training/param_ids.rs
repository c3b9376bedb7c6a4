//! Parameter identities across a checkpoint.
//!
//! burn's optimizers keep each parameter's state (AdamW's moments and step
//! count) under the parameter's [`ParamId`], a number drawn when the
//! parameter is created; weights loaded from safetensors go into a freshly
//! initialised module whose parameters have new ids. Saved beside the
//! optimizer states, [`ParamIds`] (each parameter's path in the module,
//! as burn's optimizer names it, and its id) lets a resumed training give
//! the loaded parameters their old ids, so that the loaded states find
//! them again instead of restarting from zero.

use std::collections::BTreeMap;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

/// Each float parameter's id, by its dotted path in the module.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ParamIds(BTreeMap<String, u64>);

/// Tracks the dotted path of the parameter being visited or mapped.
#[derive(Default)]
struct PathTracker(Vec<String>);

impl PathTracker {
    fn enter(&mut self, name: &str) {
        self.0.push(name.to_string());
    }

    fn exit(&mut self) {
        self.0.pop();
    }

    fn path(&self) -> String {
        self.0.join(".")
    }
}

struct Collect {
    path: PathTracker,
    ids: ParamIds,
}

impl ModuleVisitor for Collect {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.enter(name);
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.exit();
    }

    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.ids.0.insert(self.path.path(), param.id.val());
    }
}

struct Restore<'a> {
    path: PathTracker,
    ids: &'a ParamIds,
    unmatched: Vec<String>,
}

impl ModuleMapper for Restore<'_> {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.enter(name);
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.exit();
    }

    fn map_float<const D: usize>(&mut self, mut param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let path = self.path.path();
        match self.ids.0.get(&path) {
            Some(&id) => param.id = ParamId::from(id),
            None => self.unmatched.push(path),
        }
        param
    }
}

impl ParamIds {
    /// The ids of `module`'s float parameters.
    pub fn of<M: Module>(module: &M) -> Self {
        let mut collect = Collect {
            path: PathTracker::default(),
            ids: Self::default(),
        };
        module.visit(&mut collect);
        collect.ids
    }

    /// `module` with each float parameter given the id stored for its path;
    /// the paths of `module` that have no stored id are returned too (a
    /// module of another shape).
    pub fn restore<M: Module>(&self, module: M) -> (M, Vec<String>) {
        let mut restore = Restore {
            path: PathTracker::default(),
            ids: self,
            unmatched: Vec::new(),
        };
        let module = module.map(&mut restore);
        (module, restore.unmatched)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compute::seeded;
    use burn::nn::LinearConfig;
    use burn::tensor::Device;

    #[test]
    fn restored_ids_are_the_saved_ones_path_by_path() {
        let device = Device::flex();
        let init = |bias: bool| {
            seeded(&device, 0, |device| {
                LinearConfig::new(3, 2).with_bias(bias).init(device)
            })
        };
        let saved = init(true);
        let ids = ParamIds::of(&saved);
        assert_eq!(ids.0.len(), 2, "weight and bias: {ids:?}");
        let fresh = init(true);
        assert_ne!(ParamIds::of(&fresh), ids, "a new module draws new ids");
        let (restored, unmatched) = ids.restore(fresh);
        assert!(unmatched.is_empty(), "{unmatched:?}");
        assert_eq!(ParamIds::of(&restored), ids);

        let wider = init(false);
        let (_, unmatched) = ParamIds::default().restore(wider);
        assert_eq!(unmatched, vec!["weight".to_string()]);
    }
}
