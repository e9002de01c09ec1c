//! A pass over naga's IR between `process_overrides` and SPIR-V: every `if` whose
//! condition the override constants decide is replaced by the branch it takes, and
//! the module is compacted, so the SPIR-V holds only what the variant runs.
//!
//! Why: `process_overrides` folds `if (CULLED)` to `if (false)` but keeps both
//! branches and every function they call, and a driver compiles all of it before it
//! removes the dead side: lavapipe (Mesa 22.3, which keeps no compute shader in its
//! disk cache) spent 200–230 ms creating the demo's one-light pipeline, against
//! 65–75 ms before the culled loops' unrolled steps were added to the same entry point
//! (`BENCHMARKS.md`, *Only what the variant runs*). The pass changes no operation the
//! variant executes: a branch it drops is one no invocation can take.

use naga::{Block, Expression, Literal, Statement};

/// Replaces every `if` of every function and entry point whose condition is a
/// constant with the branch it takes.
///
/// The functions' expression names go too: compaction keeps every named expression,
/// and one named in a dropped branch would stay, never evaluated, which the validator
/// refuses. Names only label debug output, which illum does not ask naga to write.
pub(crate) fn decided_branches(module: &mut naga::Module) {
    for_each_body(module, prune);
    for function in functions_mut(&mut module.functions, &mut module.entry_points) {
        function.named_expressions.clear();
    }
}

/// The module's functions and its entry points' functions.
fn functions_mut<'a>(
    functions: &'a mut naga::Arena<naga::Function>,
    entry_points: &'a mut [naga::EntryPoint],
) -> impl Iterator<Item = &'a mut naga::Function> {
    let entries = entry_points.iter_mut().map(|e| &mut e.function);
    functions.iter_mut().map(|(_, f)| f).chain(entries)
}

/// Calls `visit` with the body of every function and entry point of `module` and the
/// expressions its conditions are read from.
fn for_each_body(module: &mut naga::Module, mut visit: impl FnMut(&mut Block, &Expressions)) {
    let constants = Constants {
        constants: &module.constants,
        global_expressions: &module.global_expressions,
    };
    for function in functions_mut(&mut module.functions, &mut module.entry_points) {
        let expressions = Expressions {
            local: &function.expressions,
            constants: &constants,
        };
        visit(&mut function.body, &expressions);
    }
}

/// The module's constants, which an override becomes.
struct Constants<'a> {
    constants: &'a naga::Arena<naga::Constant>,
    global_expressions: &'a naga::Arena<Expression>,
}

/// A function's expressions, and the module's constants they may name.
struct Expressions<'a> {
    local: &'a naga::Arena<Expression>,
    constants: &'a Constants<'a>,
}

/// The value of a condition that is a boolean literal or a constant of one (what
/// `process_overrides` leaves of an override, or of an expression of overrides alone).
fn decided(expressions: &Expressions, condition: naga::Handle<Expression>) -> Option<bool> {
    let global = expressions.constants.global_expressions;
    let value = match expressions.local[condition] {
        Expression::Constant(c) => &global[expressions.constants.constants[c].init],
        ref local => local,
    };
    match *value {
        Expression::Literal(Literal::Bool(b)) => Some(b),
        _ => None,
    }
}

/// The blocks a statement holds: an `if`'s two branches, a block, a loop's body and
/// continuing, a switch's cases.
pub(crate) fn nested_blocks(statement: &mut Statement) -> Vec<&mut Block> {
    match statement {
        Statement::If { accept, reject, .. } => vec![accept, reject],
        Statement::Block(inner) => vec![inner],
        Statement::Loop {
            body, continuing, ..
        } => vec![body, continuing],
        Statement::Switch { cases, .. } => cases.iter_mut().map(|c| &mut c.body).collect(),
        _ => Vec::new(),
    }
}

fn prune(block: &mut Block, expressions: &Expressions) {
    let statements = std::mem::take(block);
    for (mut statement, span) in statements.span_into_iter() {
        if let Statement::If {
            condition,
            ref mut accept,
            ref mut reject,
        } = statement
        {
            // The branch taken, in the `if`'s place: naga's structured IR scopes
            // nothing by block (locals are the function's), and `break`, `continue`
            // and `return` inside it refer to the same loop, switch and function.
            if let Some(taken) = decided(expressions, condition) {
                let mut kept = std::mem::take(if taken { accept } else { reject });
                prune(&mut kept, expressions);
                block.extend_block(kept);
                continue;
            }
        }
        for inner in nested_blocks(&mut statement) {
            prune(inner, expressions);
        }
        block.push(statement, span);
    }
}

/// How many `if`s of `module` have a decided condition (for tests: 0 after
/// [`decided_branches`]).
#[cfg(test)]
pub(crate) fn decided_left(module: &naga::Module) -> usize {
    fn count(block: &mut Block, expressions: &Expressions) -> usize {
        block
            .iter_mut()
            .map(|s| {
                let here = match *s {
                    Statement::If { condition, .. } => decided(expressions, condition),
                    _ => None,
                };
                let inside: usize = nested_blocks(s)
                    .into_iter()
                    .map(|b| count(b, expressions))
                    .sum();
                usize::from(here.is_some()) + inside
            })
            .sum()
    }
    let mut module = module.clone();
    let mut total = 0;
    for_each_body(&mut module, |body, expressions| {
        total += count(body, expressions)
    });
    total
}
