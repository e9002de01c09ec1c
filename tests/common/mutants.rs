//! Shader mutants that conformance must fail: each edits the real shader source once.

/// Which light loop a mutant breaks.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum Breaks {
    /// Both loops.
    Both,
    /// Only the one-at-a-time loop.
    Each,
    /// Only the grouped loop.
    Grouped,
    /// Only the loop over a culled list.
    Culled,
}

pub struct Mutant {
    pub name: &'static str,
    pub from: &'static str,
    pub to: &'static str,
    pub breaks: Breaks,
}

pub const MUTANTS: [Mutant; 8] = [
    Mutant {
        name: "missing δ mask",
        from: "if (n_dot_l > 0.0) {",
        to: "if (true) {",
        breaks: Breaks::Both,
    },
    Mutant {
        name: "wrong reflection vector",
        from: "px.r_eye = 2.0 * dot(px.e, px.n) * px.n - px.e;",
        to: "px.r_eye = 2.0 * dot(px.e, px.n) * px.n + px.e;",
        breaks: Breaks::Both,
    },
    Mutant {
        name: "dropped light",
        from: "for (var k = s; k < end; k++) {",
        to: "for (var k = s + 1u; k < end; k++) {",
        breaks: Breaks::Each,
    },
    Mutant {
        name: "dropped light of a group",
        from: "for (var j = 0u; j < LIGHT_GROUP; j++) {",
        to: "for (var j = 1u; j < LIGHT_GROUP; j++) {",
        breaks: Breaks::Grouped,
    },
    Mutant {
        name: "one light for a whole group",
        from: "let l = g + lane % LIGHT_GROUP;",
        to: "let l = g;",
        breaks: Breaks::Grouped,
    },
    Mutant {
        name: "unnormalised normal",
        from: "px.n = safe_normalize(raw_normal, vec3<f32>(0.0, 0.0, 1.0));",
        to: "px.n = raw_normal;",
        breaks: Breaks::Both,
    },
    Mutant {
        name: "one light for a whole culled list",
        from: "let l = tile_lights[first + k];",
        to: "let l = tile_lights[first];",
        breaks: Breaks::Culled,
    },
    Mutant {
        name: "dropped light of an unrolled culled step",
        from: "add_listed_light(px, first_light, k + 3u, &sums);",
        to: "",
        breaks: Breaks::Culled,
    },
];

impl Mutant {
    /// The mutated shader source; panics when the edit does not apply exactly once.
    pub fn source(&self) -> String {
        let source = illum::shader::SOURCE;
        assert_eq!(
            source.matches(self.from).count(),
            1,
            "{}: edit does not apply",
            self.name
        );
        source.replace(self.from, self.to)
    }
}
