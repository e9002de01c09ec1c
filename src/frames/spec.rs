//! `--frames` specs as arithmetic progressions: counted, indexed, searched and
//! checked for frames listed twice without listing the frames.

use super::{err, SpecError, MAX_FRAMES};

/// Expands a `--frames` spec into frame numbers, in the order written (see
/// [`FrameSpec::parse`]).
pub fn parse_frames(spec: &str) -> Result<Vec<i64>, SpecError> {
    let spec = FrameSpec::parse(spec)?;
    Ok(spec.frames(0..spec.len()).collect())
}

/// One item of a spec: `first`, `first + step`, … up to `last`, which is itself a
/// frame of the item.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Item {
    first: i64,
    last: i64,
    step: i64,
}

impl Item {
    fn count(self) -> u64 {
        ((i128::from(self.last) - i128::from(self.first)) / i128::from(self.step) + 1) as u64
    }

    fn nth(self, i: u64) -> i64 {
        (i128::from(self.first) + i128::from(self.step) * i128::from(i)) as i64
    }

    fn contains(self, f: i64) -> bool {
        (self.first..=self.last).contains(&f)
            && (i128::from(f) - i128::from(self.first)) % i128::from(self.step) == 0
    }
}

/// A `--frames` spec as arithmetic: counted, indexed, searched and sharded without
/// listing its frames, so a task of ten frames of `1-10000000` costs what ten frames
/// cost.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FrameSpec {
    items: Vec<Item>,
    /// The position of each item's first frame in the whole sequence.
    starts: Vec<u64>,
    len: u64,
}

impl FrameSpec {
    /// Parses a `--frames` spec.
    ///
    /// Items are separated by commas; each is `N`, `A-B`, `A-BxS` or `A-B:S` (S ≥ 1,
    /// A ≤ B), and any number may be negative (`-5-5` is −5 to 5, `-10--5` is −10 to
    /// −5). A frame listed twice is an error, since both would write the same output;
    /// so is a spec of more than [`MAX_FRAMES`] frames.
    pub fn parse(spec: &str) -> Result<FrameSpec, SpecError> {
        if spec.trim().is_empty() {
            return err("--frames is empty");
        }
        let (mut items, mut starts, mut len) = (Vec::new(), Vec::new(), 0u64);
        for item in spec.split(',') {
            let item = item.trim();
            let (first, last, step) = parse_item(item)
                .map_err(|SpecError(m)| SpecError(format!("--frames `{item}`: {m}")))?;
            let mut item = Item { first, last, step };
            item.last = item.nth(item.count() - 1);
            starts.push(len);
            len += item.count();
            if len > MAX_FRAMES as u64 {
                return err(format!("--frames `{spec}`: more than {MAX_FRAMES} frames"));
            }
            items.push(item);
        }
        if let Some(f) = first_shared(&items) {
            return err(format!("--frames `{spec}`: frame {f} is listed twice"));
        }
        Ok(FrameSpec { items, starts, len })
    }

    /// The number of frames.
    pub fn len(&self) -> usize {
        self.len as usize
    }

    /// Whether there are none (never, for a parsed spec).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The frame at position `i` of the sequence, in the order written.
    pub fn nth(&self, i: usize) -> Option<i64> {
        let i = i as u64;
        if i >= self.len {
            return None;
        }
        let k = self.starts.partition_point(|&s| s <= i) - 1;
        Some(self.items[k].nth(i - self.starts[k]))
    }

    /// The frames at positions `range`, in order.
    pub fn frames(&self, range: std::ops::Range<usize>) -> impl Iterator<Item = i64> + '_ {
        let end = range.end.min(self.len());
        (range.start..end).map(|i| self.nth(i).unwrap_or_default())
    }

    /// Whether frame `f` is in the spec.
    pub fn contains(&self, f: i64) -> bool {
        self.items.iter().any(|item| item.contains(f))
    }
}

/// The smallest frame two items share, found by a sweep over the items sorted by their
/// first frame: only items whose spans overlap are compared, each pair in closed form.
fn first_shared(items: &[Item]) -> Option<i64> {
    let mut order: Vec<Item> = items.to_vec();
    order.sort_by_key(|i| i.first);
    let mut active: Vec<Item> = Vec::new();
    for b in order {
        active.retain(|a| a.last >= b.first);
        if let Some(f) = active.iter().filter_map(|&a| shared(a, b)).min() {
            return Some(f);
        }
        active.push(b);
    }
    None
}

/// The smallest frame of both `a` and `b`: the Chinese remainder theorem on
/// `x ≡ a.first (mod a.step)`, `x ≡ b.first (mod b.step)`, in the span they share.
fn shared(a: Item, b: Item) -> Option<i64> {
    let (lo, hi) = (a.first.max(b.first), a.last.min(b.last));
    if lo > hi {
        return None;
    }
    let (sa, sb) = (i128::from(a.step), i128::from(b.step));
    let (g, inverse, _) = extended_gcd(sa, sb);
    let d = i128::from(b.first) - i128::from(a.first);
    if d % g != 0 {
        return None;
    }
    // a.first + sa·t ≡ b.first (mod sb): t ≡ (d / g)·(sa / g)⁻¹ (mod sb / g).
    let m = sb / g;
    let t = ((d / g) % m * (inverse % m)).rem_euclid(m);
    let x0 = i128::from(a.first) + sa * t;
    let lcm = sa / g * sb;
    let lo = i128::from(lo);
    let x = if x0 >= lo {
        x0
    } else {
        x0 + (lo - x0 + lcm - 1) / lcm * lcm
    };
    (x <= i128::from(hi)).then_some(x as i64)
}

/// `(g, x, y)` with `a·x + b·y = g = gcd(a, b)`.
fn extended_gcd(a: i128, b: i128) -> (i128, i128, i128) {
    if b == 0 {
        (a, 1, 0)
    } else {
        let (g, x, y) = extended_gcd(b, a % b);
        (g, y, x - a / b * y)
    }
}

/// One item: `N`, `A-B`, `A-BxS` or `A-B:S`.
fn parse_item(item: &str) -> Result<(i64, i64, i64), SpecError> {
    if item.is_empty() {
        return err("empty item");
    }
    let (range, step) = match item.find(['x', ':']) {
        Some(k) => (&item[..k], Some(&item[k + 1..])),
        None => (item, None),
    };
    let (first, rest) = number(range)?;
    let (last, rest, is_range) = match rest.strip_prefix('-') {
        Some(r) => {
            let (last, rest) = number(r)?;
            (last, rest, true)
        }
        None => (first, rest, false),
    };
    if !rest.is_empty() {
        return err(format!("unexpected `{rest}`"));
    }
    let step = match step {
        None => 1,
        Some(_) if !is_range => return err("a step needs a range (A-BxS)"),
        Some(s) => match s.trim().parse::<i64>() {
            Ok(s) if s >= 1 => s,
            _ => return err(format!("the step `{s}` must be a whole number ≥ 1")),
        },
    };
    if first > last {
        return err(format!("the range starts after it ends ({first} > {last})"));
    }
    Ok((first, last, step))
}

/// A leading integer with an optional minus sign, and the rest of the text.
fn number(s: &str) -> Result<(i64, &str), SpecError> {
    let digits_from = usize::from(s.starts_with('-'));
    let end = s[digits_from..]
        .find(|c: char| !c.is_ascii_digit())
        .map_or(s.len(), |k| k + digits_from);
    if end == digits_from {
        return err(format!("expected a frame number at `{s}`"));
    }
    s[..end]
        .parse::<i64>()
        .map(|n| (n, &s[end..]))
        .map_err(|_| SpecError(format!("frame number `{}` is out of range", &s[..end])))
}

#[cfg(test)]
mod tests {
    use super::super::chunk;
    use super::*;

    /// The arithmetic agrees with listing the frames one by one, on specs whose
    /// progressions interleave, touch and nest.
    #[test]
    fn a_spec_is_counted_indexed_and_searched_as_its_list() {
        for spec in [
            "1-10x2,2-10x2",
            "1-100x3,2-100x3,0-99x3",
            "-7-7:5,100",
            "1-4,10-12x2,-3",
            "5",
            "1-1000000000000x999999999999",
        ] {
            let s = FrameSpec::parse(spec).unwrap();
            let listed = parse_frames(spec).unwrap();
            assert_eq!(s.len(), listed.len(), "{spec}");
            for (i, &f) in listed.iter().enumerate() {
                assert_eq!(s.nth(i), Some(f), "{spec} [{i}]");
                assert!(s.contains(f), "{spec}: {f}");
            }
            assert_eq!(s.nth(listed.len()), None);
            let lo = *listed.iter().min().unwrap();
            for f in lo - 3..lo + 40 {
                assert_eq!(s.contains(f), listed.contains(&f), "{spec}: {f}");
            }
        }
        for (spec, twice) in [
            ("1-10x2,3-20x4", 3),
            ("1-100x6,4-100x3", 7),
            ("2-10x2,1-9x3", 4),
            ("1-3,2", 2),
            ("10-20,0-100x5", 10),
        ] {
            let e = FrameSpec::parse(spec).unwrap_err().0;
            assert!(
                e.contains(&format!("frame {twice} is listed twice")),
                "{spec}: {e}"
            );
        }
        assert!(FrameSpec::parse("1-10x2,2-10x2,0-100x4").is_err());
        // Every pair of small progressions, against listing them.
        let small = |k: i64| Item {
            first: k % 7 - 3,
            last: k % 7 - 3 + (k / 7) % 9 / (k / 63 % 4 + 1) * (k / 63 % 4 + 1),
            step: k / 63 % 4 + 1,
        };
        for i in 0..252 {
            for j in 0..252 {
                let (a, b) = (small(i), small(j));
                let list = |x: Item| (0..x.count()).map(move |n| x.nth(n));
                let brute = list(a).filter(|f| b.contains(*f)).min();
                assert_eq!(shared(a, b), brute, "{a:?} {b:?}");
            }
        }
        assert!(FrameSpec::parse("1-13x4,3-11x4").is_ok());
    }

    #[test]
    fn a_ten_million_frame_spec_costs_nothing_to_shard() {
        let s = FrameSpec::parse("1-10000000").unwrap();
        assert_eq!(s.len(), 10_000_000);
        let shard: Vec<i64> = s.frames(chunk(s.len(), 10, 999_999).unwrap()).collect();
        assert_eq!(shard, (9_999_991..=10_000_000).collect::<Vec<_>>());
    }
}
