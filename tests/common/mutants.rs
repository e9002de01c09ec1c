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
    /// Only the one-at-a-time loop written out (`LightLoop::Unrolled`).
    Unrolled,
    /// Only the loop over a culled list that each invocation reads alone (`main`, and
    /// the grouped list loop where a subgroup's pixels shade different lists).
    Culled,
    /// Only the grouped loop over a culled list (`main_list_grouped`).
    CulledGrouped,
    /// Only lights with some falloff models and not others (`FALLOFF_MODELS`): the
    /// suite's falloff cases.
    FalloffModels,
}

pub struct Mutant {
    pub name: &'static str,
    pub from: &'static str,
    pub to: &'static str,
    pub breaks: Breaks,
}

pub const MUTANTS: [Mutant; 20] = [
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
        name: "dropped light of the written-out loop",
        from: "add_unrolled_light(px, held[2], sums);",
        to: "",
        breaks: Breaks::Unrolled,
    },
    Mutant {
        name: "dropped light of a group",
        from: "for (var j = 0u; j < LIGHT_GROUP; j++) {",
        to: "for (var j = 1u; j < LIGHT_GROUP; j++) {",
        breaks: Breaks::Grouped,
    },
    Mutant {
        name: "one light for a whole group",
        from: "let held = chunk_light(g + lane % LIGHT_GROUP);",
        to: "let held = chunk_light(g);",
        breaks: Breaks::Grouped,
    },
    Mutant {
        name: "an integer shininess squared once too few",
        from: "if ((INTEGER_SHININESS >> (bit + 1u)) != 0u) {",
        to: "if ((INTEGER_SHININESS >> (bit + 2u)) != 0u) {",
        breaks: Breaks::Both,
    },
    Mutant {
        name: "unnormalised normal",
        from: "px.n = safe_normalize(raw_normal, vec3<f32>(0.0, 0.0, 1.0));",
        to: "px.n = raw_normal;",
        breaks: Breaks::Both,
    },
    Mutant {
        name: "one light for a whole culled list",
        from: "return listed_light(tile_lights[first + k]);",
        to: "return listed_light(tile_lights[first]);",
        breaks: Breaks::Culled,
    },
    Mutant {
        name: "dropped light of an unrolled culled step",
        from: "add_listed_light(px, list_light(first, k + 3u), sums);",
        to: "",
        breaks: Breaks::Culled,
    },
    Mutant {
        name: "dropped light of a grouped culled step",
        from: "add_listed_light(px, shuffled_light(held, 5u), sums);",
        to: "",
        breaks: Breaks::CulledGrouped,
    },
    Mutant {
        name: "a grouped culled light from the wrong invocation",
        from: "add_listed_light(px, shuffled_light(held, 7u), sums);",
        to: "add_listed_light(px, shuffled_light(held, 6u), sums);",
        breaks: Breaks::CulledGrouped,
    },
    Mutant {
        name: "a grouped culled light's falloff not shuffled",
        from: "light.attenuation = subgroupShuffle(held.attenuation, j);",
        to: "light.attenuation = held.attenuation;",
        breaks: Breaks::CulledGrouped,
    },
    Mutant {
        name: "a subgroup's different lists shaded as one",
        from: "subgroupAll(cluster == shared_cluster || cluster == NO_CLUSTER)",
        to: "true",
        breaks: Breaks::CulledGrouped,
    },
    Mutant {
        name: "a grouped culled list's rest dropped",
        from: "add_listed_group(px, first, k, lane, sums);\n    }\n    for (; k < count; k++) {",
        to: "add_listed_group(px, first, k, lane, sums);\n    }\n    for (; k < 0u; k++) {",
        breaks: Breaks::CulledGrouped,
    },
    Mutant {
        name: "a subgroup's different lists not shaded",
        from: "    } else if (surface) {\n        add_cluster_lights(px, cluster, &sums);",
        to: "    } else if (surface) {",
        breaks: Breaks::CulledGrouped,
    },
    Mutant {
        name: "a subgroup's union missing a neighbour's cluster",
        from: "for (var step = 1u; step < size; step <<= 1u) {",
        to: "for (var step = 2u; step < size; step <<= 1u) {",
        breaks: Breaks::CulledGrouped,
    },
    Mutant {
        name: "a subgroup across two tiles shaded as the first tile's union",
        from: "subgroupAll(tile == shared_tile || tile == NO_CLUSTER)",
        to: "true",
        breaks: Breaks::CulledGrouped,
    },
    Mutant {
        name: "an OpenGL spot's cone evaluated only with glTF spots",
        from: "if ((FALLOFF_MODELS & 4u) != 0u && models.y == 1u) {",
        to: "if ((FALLOFF_MODELS & 8u) != 0u && models.y == 1u) {",
        breaks: Breaks::FalloffModels,
    },
    Mutant {
        name: "glTF attenuation evaluated only with OpenGL attenuation",
        from: "} else if ((FALLOFF_MODELS & 2u) != 0u && models.x == 2u) {",
        to: "} else if ((FALLOFF_MODELS & 1u) != 0u && models.x == 2u) {",
        breaks: Breaks::FalloffModels,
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
