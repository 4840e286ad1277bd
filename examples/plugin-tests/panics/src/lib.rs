//! A plugin whose registration registers one kind and then panics: the host must report the
//! panic and keep none of its kinds.
#![forbid(unsafe_code)]

use ace_core::Registry;

fn register(r: &mut Registry) {
    r.approver("half-loaded", |_: ace_core::registry::NoKeys, _| {
        Ok(Box::new(ace_core::approve::AutoApprover))
    });
    panic!("the panics test plugin fails during registration on purpose")
}

ace_core::export_plugin!(register);
