//! The one declaration of a stack's slots. Everything that lists the slots — [`Slot`](crate::Slot),
//! the [`Registry`](crate::Registry)'s factories and its register / build methods, the built
//! [`Stack`](crate::Stack), the plugin panic guard — is generated from this table, so adding a
//! slot is one line here plus its trait and its guard.

/// Calls `$callback!` with the slot table, one row per slot, in the order of `Slot::ALL` (the
/// order a stack file lists and `ace kinds` prints them):
///
/// `Variant, "table name", Trait, register method (also the Stack and Registry field), build method;`
macro_rules! with_slots {
    ($callback:ident) => {
        $callback! {
            Planner, "planner", Planner, planner, build_planner;
            Grounder, "grounder", Grounder, grounder, build_grounder;
            Tracker, "tracker", Tracker, tracker, build_tracker;
            Policy, "policy", VaPolicy, policy, build_policy;
            Arm, "arm", Arm, arm, build_arm;
            Camera, "camera", Camera, camera, build_camera;
            Approval, "approval", Approver, approver, build_approver;
            Memory, "memory", MemoryStore, memory, build_memory;
        }
    };
}
