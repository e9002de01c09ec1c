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
    let constants = Constants {
        constants: &module.constants,
        global_expressions: &module.global_expressions,
    };
    let functions = module.functions.iter_mut().map(|(_, f)| f);
    for function in functions.chain(module.entry_points.iter_mut().map(|e| &mut e.function)) {
        let expressions = Expressions {
            local: &function.expressions,
            constants: &constants,
        };
        prune(&mut function.body, &expressions);
        function.named_expressions.clear();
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

fn prune(block: &mut Block, expressions: &Expressions) {
    let statements = std::mem::take(block);
    for (statement, span) in statements.span_into_iter() {
        match statement {
            Statement::If {
                condition,
                mut accept,
                mut reject,
            } => match decided(expressions, condition) {
                // The branch taken, in the `if`'s place: naga's structured IR scopes
                // nothing by block (locals are the function's), and `break`, `continue`
                // and `return` inside it refer to the same loop, switch and function.
                Some(taken) => {
                    let mut kept = if taken { accept } else { reject };
                    prune(&mut kept, expressions);
                    block.extend_block(kept);
                }
                None => {
                    prune(&mut accept, expressions);
                    prune(&mut reject, expressions);
                    block.push(
                        Statement::If {
                            condition,
                            accept,
                            reject,
                        },
                        span,
                    );
                }
            },
            Statement::Block(mut inner) => {
                prune(&mut inner, expressions);
                block.push(Statement::Block(inner), span);
            }
            Statement::Loop {
                mut body,
                mut continuing,
                break_if,
            } => {
                prune(&mut body, expressions);
                prune(&mut continuing, expressions);
                block.push(
                    Statement::Loop {
                        body,
                        continuing,
                        break_if,
                    },
                    span,
                );
            }
            Statement::Switch {
                selector,
                mut cases,
            } => {
                for case in &mut cases {
                    prune(&mut case.body, expressions);
                }
                block.push(Statement::Switch { selector, cases }, span);
            }
            other => block.push(other, span),
        }
    }
}

/// How many `if`s of `module` have a decided condition (for tests: 0 after
/// [`decided_branches`]).
#[cfg(test)]
pub(crate) fn decided_left(module: &naga::Module) -> usize {
    fn count(block: &Block, expressions: &Expressions) -> usize {
        block
            .iter()
            .map(|s| match s {
                Statement::If {
                    condition,
                    accept,
                    reject,
                } => {
                    usize::from(decided(expressions, *condition).is_some())
                        + count(accept, expressions)
                        + count(reject, expressions)
                }
                Statement::Block(b) => count(b, expressions),
                Statement::Loop {
                    body, continuing, ..
                } => count(body, expressions) + count(continuing, expressions),
                Statement::Switch { cases, .. } => {
                    cases.iter().map(|c| count(&c.body, expressions)).sum()
                }
                _ => 0,
            })
            .sum()
    }
    let constants = Constants {
        constants: &module.constants,
        global_expressions: &module.global_expressions,
    };
    let functions = module.functions.iter().map(|(_, f)| f);
    functions
        .chain(module.entry_points.iter().map(|e| &e.function))
        .map(|f| {
            let expressions = Expressions {
                local: &f.expressions,
                constants: &constants,
            };
            count(&f.body, &expressions)
        })
        .sum()
}
