//! Upper bounds on the encoded size of a reply, from what it will hold: so that a server
//! can refuse a reply over [`MAX_REPLY_BYTES`](crate::limits::MAX_REPLY_BYTES) before it
//! computes it.
//!
//! Each bound is the encoded length of the largest message of the same shape, found by
//! encoding that message: every number the longest either encoding writes it (24
//! characters in JSON, as in `-2.2250738585072014e-308`; eight bytes in postcard, whatever
//! the value), every kind and status its longest name, every count its longest varint.
//! Ids, names and messages then add their own encoded length, which is known exactly.
//! Encoding the largest message rather than counting its bytes by hand keeps a bound
//! true when a message gains a field.

use std::sync::OnceLock;

use crate::codec::Format;
use crate::error::{ErrorBody, ErrorCode};
use crate::limits::MAX_VECTOR;
use crate::messages::{
    BarrierKind, BarrierReply, BatchReply, BatchResult, Borrowed, FilterOutcome, FilterReply,
    Holder, LeastBarrier, Owned,
};

/// A number that JSON writes as long as any `f64` (ryu's longest, 24 characters).
const LONGEST_F64: f64 = -2.225_073_858_507_201_4e-308;

/// Bytes of the varint of `n` in postcard.
fn varint_len(n: usize) -> usize {
    let bits = usize::BITS - n.leading_zeros();
    (bits.max(1) as usize).div_ceil(7)
}

/// The encoded lengths of the largest messages of each shape, with empty ids and names.
#[derive(Debug)]
struct Largest {
    /// A barrier whose critical point is in the plane, by
    /// `state_dim * (MAX_VECTOR + 1) + input_dim`.
    barrier: Vec<usize>,
    /// What a critical point in space adds to a barrier over one in the plane.
    space_point: usize,
    /// A reply without barriers or least barrier, by `input_dim`.
    reply: Vec<usize>,
    /// What a least barrier with an empty id adds to a reply without one.
    least: usize,
    /// What one more holder with an empty id adds to `blocked_by`, its separator included.
    holder: usize,
    /// A batch result around a reply, less that reply.
    ok_frame: usize,
    /// A batch result refused with the longest code and an empty message.
    error: usize,
    /// A batch reply without results.
    batch: usize,
}

fn longest_name<T: Copy>(all: &[T], name: impl Fn(T) -> &'static str) -> T {
    *all.iter()
        .max_by_key(|&&t| name(t).len())
        .expect("a non-empty list")
}

/// The largest barrier with `point_dim` entries of `z`, `state_dim` of `grad` and
/// `input_dim` of `lg_h`, its numbers taken from `numbers` (all [`LONGEST_F64`], at least
/// as many as any).
fn barrier(
    numbers: &[f64],
    point_dim: usize,
    state_dim: usize,
    input_dim: usize,
) -> BarrierReply<Borrowed<'_>> {
    BarrierReply {
        kind: longest_name(&BarrierKind::ALL, BarrierKind::as_str),
        id: "",
        h: LONGEST_F64,
        sd: LONGEST_F64,
        grad: &numbers[..state_dim],
        lf_h: LONGEST_F64,
        lg_h: &numbers[..input_dim],
        z: &numbers[..point_dim],
    }
}

/// The largest reply without barriers or least barrier whose input has `input_dim`
/// entries, taken from `numbers` as in [`barrier`].
fn reply(numbers: &[f64], input_dim: usize) -> FilterReply<Borrowed<'_>> {
    FilterReply {
        u: &numbers[..input_dim],
        status: longest_name(&FilterOutcome::ALL, FilterOutcome::as_str),
        violation: LONGEST_F64,
        map_version: u64::MAX,
        least: None,
        blocked_by: Vec::new(),
        barriers: Vec::new(),
        compute_us: LONGEST_F64,
    }
}

impl Largest {
    fn of(format: Format) -> Self {
        let numbers = [LONGEST_F64; MAX_VECTOR];
        let dims = 0..=MAX_VECTOR;
        let space_point = format.encode(&barrier(&numbers, 3, 0, 0)).len()
            - format.encode(&barrier(&numbers, 2, 0, 0)).len();
        let barrier = dims
            .clone()
            .flat_map(|s| dims.clone().map(move |i| (s, i)))
            .map(|(s, i)| format.encode(&barrier(&numbers, 2, s, i)).len())
            .collect();
        let reply: Vec<usize> = dims
            .map(|i| format.encode(&self::reply(&numbers, i)).len())
            .collect();
        let with_least = FilterReply {
            least: Some(LeastBarrier {
                kind: longest_name(&BarrierKind::ALL, BarrierKind::as_str),
                id: "",
                h: LONGEST_F64,
            }),
            ..self::reply(&numbers, 0)
        };
        let least = format.encode(&with_least).len() - reply[0];
        let holding = |count: usize| {
            let holder = Holder {
                kind: longest_name(&BarrierKind::ALL, BarrierKind::as_str),
                id: "",
            };
            let held = FilterReply {
                blocked_by: vec![holder; count],
                ..self::reply(&numbers, 0)
            };
            format.encode(&held).len()
        };
        // The second holder adds one and its separator (JSON's first has none).
        let holder = holding(2) - holding(1);
        let result_len = |result: BatchResult<Borrowed<'_>, &str>| {
            let mut run = Vec::new();
            format.encode_results(&mut run, &[result]);
            run.len()
        };
        let ok = result_len(BatchResult {
            robot: "",
            outcome: Ok(self::reply(&numbers, 0)),
        });
        let code = longest_name(&ErrorCode::TABLE, |(_, name)| name).0;
        let error = result_len(BatchResult {
            robot: "",
            outcome: Err(ErrorBody::new(code, "")),
        });
        let batch = format
            .encode(&BatchReply::<Owned> {
                map_version: u64::MAX,
                results: Vec::new(),
            })
            .len();
        Self {
            barrier,
            space_point,
            ok_frame: ok - reply[0],
            reply,
            least,
            holder,
            error,
            batch,
        }
    }

    fn get(format: Format) -> &'static Largest {
        static JSON: OnceLock<Largest> = OnceLock::new();
        static POSTCARD: OnceLock<Largest> = OnceLock::new();
        match format {
            Format::Json => JSON.get_or_init(|| Largest::of(Format::Json)),
            Format::Postcard => POSTCARD.get_or_init(|| Largest::of(Format::Postcard)),
        }
    }
}

impl Format {
    /// The encoded length of the string `s`, exactly: JSON's quotes and escapes (`\"`,
    /// `\\`, the two-character escapes of control characters, `\u00XX` for the rest), or
    /// postcard's varint length and bytes.
    pub fn str_len(self, s: &str) -> usize {
        match self {
            Format::Json => {
                let escaped: usize = s
                    .bytes()
                    .map(|b| match b {
                        b'"' | b'\\' | b'\x08' | b'\x0c' | b'\n' | b'\r' | b'\t' => 2,
                        0..=0x1f => 6,
                        _ => 1,
                    })
                    .sum();
                escaped + 2
            }
            Format::Postcard => varint_len(s.len()) + s.len(),
        }
    }

    /// An upper bound, bytes, on a [`FilterReply`] whose input has `input_dim` entries,
    /// without a least barrier, with `barriers` barriers and `holders` holders in
    /// `blocked_by` not counted in: add each barrier's
    /// [`barrier_bound`](Self::barrier_bound), each holder's
    /// [`holder_bound`](Self::holder_bound), and [`least_bound`](Self::least_bound) for a
    /// least barrier.
    pub fn reply_bound(self, input_dim: usize, barriers: usize, holders: usize) -> usize {
        let frame = match Largest::get(self).reply.get(input_dim) {
            Some(&n) => n,
            None => self
                .encode(&reply(&vec![LONGEST_F64; input_dim], input_dim))
                .len(),
        };
        match self {
            // Separators are counted with the barriers.
            Format::Json => frame,
            Format::Postcard => frame + varint_len(barriers) - 1 + varint_len(holders) - 1,
        }
    }

    /// An upper bound, bytes, on what one holder of id `id` adds to a reply's
    /// `blocked_by`, its separator included.
    pub fn holder_bound(self, id: &str) -> usize {
        Largest::get(self).holder + self.str_len(id) - self.str_len("")
    }

    /// An upper bound, bytes, on what one barrier adds to a reply: id `id`, `point_dim`
    /// entries of `z` (the map's dimension, 2 or 3), `state_dim` of `grad` and `input_dim`
    /// of `lg_h`, its separator included.
    pub fn barrier_bound(
        self,
        point_dim: usize,
        state_dim: usize,
        input_dim: usize,
        id: &str,
    ) -> usize {
        let largest = Largest::get(self);
        let tabled = state_dim <= MAX_VECTOR && input_dim <= MAX_VECTOR;
        let empty = match point_dim {
            2 | 3 if tabled => {
                let plane = largest.barrier[state_dim * (MAX_VECTOR + 1) + input_dim];
                plane
                    + if point_dim == 3 {
                        largest.space_point
                    } else {
                        0
                    }
            }
            _ => {
                let numbers = vec![LONGEST_F64; state_dim.max(input_dim).max(point_dim)];
                (self.encode(&barrier(&numbers, point_dim, state_dim, input_dim))).len()
            }
        };
        let separator = usize::from(self == Format::Json);
        empty + self.str_len(id) - self.str_len("") + separator
    }

    /// An upper bound, bytes, on what a least barrier of id `id` adds to a reply without
    /// one.
    pub fn least_bound(self, id: &str) -> usize {
        Largest::get(self).least + self.str_len(id) - self.str_len("")
    }

    /// An upper bound, bytes, on what robot `robot`'s result adds to a batch reply when
    /// it is answered with a reply of at most `reply` bytes, its separator included.
    pub fn ok_result_bound(self, robot: &str, reply: usize) -> usize {
        let separator = usize::from(self == Format::Json);
        Largest::get(self).ok_frame + self.str_len(robot) - self.str_len("") + reply + separator
    }

    /// What robot `robot`'s result adds to a batch reply when it is refused with `error`,
    /// its separator included: exactly, as encoded.
    pub fn error_result_len(self, robot: &str, error: &ErrorBody) -> usize {
        let mut run = Vec::new();
        self.encode_results(
            &mut run,
            &[BatchResult::<Borrowed<'_>, &str> {
                robot,
                outcome: Err(error.clone()),
            }],
        );
        run.len() + usize::from(self == Format::Json)
    }

    /// An upper bound, bytes, on what robot `robot`'s result adds to a batch reply when
    /// it is refused with any code and a message that encodes to at most `message` bytes
    /// beyond an empty one's (see [`cut_message`](Self::cut_message)), its separator
    /// included.
    pub fn error_result_bound(self, robot: &str, message: usize) -> usize {
        let separator = usize::from(self == Format::Json);
        let prefix = match self {
            Format::Json => 0,
            Format::Postcard => varint_len(message) - 1,
        };
        Largest::get(self).error + self.str_len(robot) - self.str_len("")
            + message
            + prefix
            + separator
    }

    /// An upper bound, bytes, on a batch reply of `count` results, the results not
    /// counted in (their separators are counted with them).
    pub fn batch_frame_bound(self, count: usize) -> usize {
        let frame = Largest::get(self).batch;
        match self {
            Format::Json => frame,
            Format::Postcard => frame + varint_len(count) - 1,
        }
    }

    /// Cuts `message`, at a character, so that it encodes to at most `max` bytes beyond
    /// an empty message's (its JSON escapes, or its UTF-8 bytes in postcard); a message
    /// that was cut ends in `…`.
    pub fn cut_message(self, message: &mut String, max: usize) {
        let extra = |s: &str| self.str_len(s) - self.str_len("") - prefix_len(self, s);
        if extra(message) <= max {
            return;
        }
        let mark = "…";
        let room = max.saturating_sub(extra(mark));
        let mut used = 0;
        let mut end = 0;
        for (at, c) in message.char_indices() {
            let mut buf = [0; 4];
            let n = extra(c.encode_utf8(&mut buf));
            if used + n > room {
                break;
            }
            used += n;
            end = at + c.len_utf8();
        }
        message.truncate(end);
        if extra(mark) <= max {
            message.push_str(mark);
        }
    }
}

/// The bytes of `s`'s length prefix beyond an empty string's (postcard's varint).
fn prefix_len(format: Format, s: &str) -> usize {
    match format {
        Format::Json => 0,
        Format::Postcard => varint_len(s.len()) - 1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small deterministic generator (xorshift), so that the test needs no dependency.
    struct Rng(u64);

    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            self.0
        }
        fn below(&mut self, n: usize) -> usize {
            (self.next() % n as u64) as usize
        }
        /// Any finite `f64` from random bits, a short one, or a tiny negative one.
        fn number(&mut self) -> f64 {
            let x = f64::from_bits(self.next());
            match self.below(3) {
                0 if x.is_finite() => x,
                1 => self.below(1000) as f64 * 0.125,
                _ => -(self.next() as f64) * 1e-320,
            }
        }
        /// Up to `max` characters, quotes, backslashes, control and multi-byte ones among
        /// them.
        fn text(&mut self, max: usize) -> String {
            const CHARS: [char; 10] = ['a', 'Z', '7', '"', '\\', '\n', '\u{1}', 'é', '…', '@'];
            (0..self.below(max + 1))
                .map(|_| CHARS[self.below(CHARS.len())])
                .collect()
        }
    }

    #[test]
    fn the_longest_number_is_the_longest_json_writes() {
        let longest = serde_json::to_string(&LONGEST_F64).unwrap().len();
        assert_eq!(longest, 24);
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        for _ in 0..100_000 {
            let x = f64::from_bits(rng.next());
            assert!(serde_json::to_string(&x).unwrap().len() <= longest, "{x:e}");
        }
    }

    #[test]
    fn str_len_is_the_encoded_length() {
        let mut rng = Rng(7);
        for _ in 0..2_000 {
            let s = rng.text(300);
            for format in [Format::Json, Format::Postcard] {
                assert_eq!(
                    format.str_len(&s),
                    format.encode(&s).len(),
                    "{format:?} {s:?}"
                );
            }
        }
    }

    /// What a batch robot's result will be: a reply, or an error whose message is cut to
    /// an allowance.
    enum Planned {
        Reply(FilterReply),
        Refused { message: String, allowance: usize },
    }

    /// Random batch replies, in both encodings, with every selection of parts, encode to
    /// no more than the sum of their parts' bounds, and each reply to no more than its
    /// own.
    #[test]
    fn the_bounds_bound_what_is_encoded() {
        let mut rng = Rng(0x2545_f491_4f6c_dd1d);
        for round in 0..300 {
            let point_dim = 2 + rng.below(2);
            let state_dim = 1 + rng.below(MAX_VECTOR);
            let input_dim = 1 + rng.below(MAX_VECTOR);
            let plans: Vec<(String, Planned)> = (0..rng.below(12))
                .map(|_| {
                    let robot = rng.text(40);
                    if rng.below(4) == 0 {
                        let message = rng.text(400);
                        let allowance = rng.below(300);
                        return (robot, Planned::Refused { message, allowance });
                    }
                    let mut barriers: Vec<BarrierReply> = (0..rng.below(20))
                        .map(|_| BarrierReply {
                            kind: BarrierKind::ALL[rng.below(3)],
                            id: rng.text(130),
                            h: rng.number(),
                            sd: rng.number(),
                            grad: (0..state_dim).map(|_| rng.number()).collect(),
                            lf_h: rng.number(),
                            lg_h: (0..input_dim).map(|_| rng.number()).collect(),
                            z: (0..point_dim).map(|_| rng.number()).collect(),
                        })
                        .collect();
                    // Every selection of parts: the least barrier (one of the list's, or
                    // of a list not sent), the list, both or neither.
                    let least = (rng.below(2) == 0).then(|| LeastBarrier {
                        kind: BarrierKind::ALL[rng.below(3)],
                        id: barriers
                            .first()
                            .map_or_else(|| rng.text(130), |b| b.id.clone()),
                        h: rng.number(),
                    });
                    let blocked_by: Vec<Holder> = (0..rng.below(4) * rng.below(60))
                        .map(|_| Holder {
                            kind: BarrierKind::ALL[rng.below(3)],
                            id: rng.text(130),
                        })
                        .collect();
                    if rng.below(2) == 0 {
                        barriers.clear();
                    }
                    let reply = FilterReply {
                        u: (0..input_dim).map(|_| rng.number()).collect(),
                        status: FilterOutcome::ALL[rng.below(3)],
                        violation: rng.number(),
                        map_version: rng.next() >> rng.below(64),
                        least,
                        blocked_by,
                        barriers,
                        compute_us: rng.number(),
                    };
                    (robot, Planned::Reply(reply))
                })
                .collect();
            for format in [Format::Json, Format::Postcard] {
                let mut bound = format.batch_frame_bound(plans.len());
                let mut results = Vec::new();
                for (k, (robot, plan)) in plans.iter().enumerate() {
                    let (outcome, result_bound) = match plan {
                        Planned::Reply(reply) => {
                            let holders = reply.blocked_by.len();
                            let frame =
                                format.reply_bound(input_dim, reply.barriers.len(), holders)
                                    + reply
                                        .least
                                        .as_ref()
                                        .map_or(0, |l| format.least_bound(&l.id))
                                    + (reply.blocked_by.iter())
                                        .map(|h| format.holder_bound(&h.id))
                                        .sum::<usize>();
                            let own = reply.barriers.iter().fold(frame, |sum, b| {
                                sum + format.barrier_bound(point_dim, state_dim, input_dim, &b.id)
                            });
                            let encoded = format.encode(reply).len();
                            assert!(
                                encoded <= own,
                                "{format:?}, round {round}: {encoded} > {own}"
                            );
                            (Ok(reply.clone()), format.ok_result_bound(robot, own))
                        }
                        Planned::Refused { message, allowance } => {
                            let mut cut = message.clone();
                            format.cut_message(&mut cut, *allowance);
                            assert!(message.starts_with(cut.trim_end_matches('…')));
                            let code = ErrorCode::TABLE[k % ErrorCode::TABLE.len()].0;
                            let error = ErrorBody::new(code, cut);
                            let exact = format.error_result_len(robot, &error);
                            let bound = format.error_result_bound(robot, *allowance);
                            assert!(
                                exact <= bound,
                                "{format:?}, round {round}: {exact} > {bound}"
                            );
                            (Err(error), bound)
                        }
                    };
                    bound += result_bound;
                    results.push(BatchResult {
                        robot: robot.clone(),
                        outcome,
                    });
                }
                let whole = BatchReply {
                    map_version: u64::MAX,
                    results,
                };
                let encoded = format.encode(&whole).len();
                assert!(
                    encoded <= bound,
                    "{format:?}, round {round}: {encoded} > {bound}"
                );
            }
        }
    }

    #[test]
    fn a_cut_message_ends_in_an_ellipsis_within_its_allowance() {
        for format in [Format::Json, Format::Postcard] {
            let mut m = "x\"".repeat(300);
            format.cut_message(&mut m, 100);
            assert!(m.ends_with('…'), "{m}");
            let extra = format.str_len(&m) - format.str_len("") - prefix_len(format, &m);
            assert!((95..=100).contains(&extra), "{format:?}: {extra}");
            let mut short = "fits".to_string();
            format.cut_message(&mut short, 100);
            assert_eq!(short, "fits");
        }
    }
}
