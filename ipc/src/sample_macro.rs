//! One definition per sample type: [`sample_type!`](crate::sample_type) writes the struct
//! and everything that follows from its field list, so a field is named, typed and given
//! its unit in exactly one place.
//!
//! From one definition the macro produces:
//! - the `#[repr(C)]` struct with its doc comments and `Debug, Clone, Copy, Default,
//!   PartialEq` (every field public);
//! - [`SampleType`](crate::SampleType): the versioned `TYPE_NAME`, the field table
//!   [`SampleType::FIELDS`](crate::SampleType::FIELDS) (name, [`FieldKind`], unit, whether
//!   the field is a wall-clock measurement) and the words in layout order
//!   (`for_each_word`, `word`, `from_words`): what the recording's CDR schema and encoder,
//!   the replay's compared fields and the test fixtures are built from;
//! - [`Sequenced`](crate::Sequenced): `seq()`;
//! - `value_bits()` and `VALUE_WORDS`: the bits of every field that is not a wall-clock
//!   instant or duration, in field order (`f64` as `f64::to_bits`);
//! - with the `transport` feature of `rsm-ipc` only: iceoryx2's `ZeroCopySend` with the
//!   versioned type name as its type name (so a process built with another layout cannot
//!   connect);
//! - compile-time checks: every field sits at the offset of the sum of the sizes before it
//!   (no padding: the CDR body is the struct's bytes), the sizes add up to the struct's size,
//!   and `seq` is the first word.
//!
//! Field types are `u64`, `f64` and `[f64; N]` ([`FieldType`]; sealed): 8-byte words, so the
//! layout is the same on every target and in CDR.

/// The type of a sample field. Every field is one or more 8-byte words.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldKind {
    /// `u64`: sequence numbers, instants and durations in ns, counts, flags.
    U64,
    /// `f64`.
    F64,
    /// `[f64; N]`, e.g. a (d, q) pair or (a, b, c) phases.
    F64Array(usize),
}

impl FieldKind {
    /// Number of 8-byte words of a field of this kind.
    pub const fn words(self) -> usize {
        match self {
            Self::U64 | Self::F64 => 1,
            Self::F64Array(n) => n,
        }
    }
}

/// What a sample type declares about one of its fields (the table
/// [`SampleType::FIELDS`](crate::SampleType::FIELDS), in layout order).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FieldInfo {
    /// The field's name, e.g. `i_abc_a`.
    pub name: &'static str,
    /// Its type.
    pub kind: FieldKind,
    /// Its unit (`"A"`, `"rad/s"`, `"ns"`, ...; empty for counts, flags and ratios).
    pub unit: &'static str,
    /// A wall-clock instant or duration, which no two runs repeat: left out of
    /// `value_bits` and of what a re-run compares.
    pub wall_clock: bool,
}

/// One 8-byte word of a sample, with its type, so that equality is bit equality.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Word {
    /// A word of an `f64` field (or of an `[f64; N]` field).
    F64(f64),
    /// A word of a `u64` field.
    U64(u64),
}

impl Word {
    /// The word's bits (`f64::to_bits` for a float): two words are identical when their bits
    /// are.
    pub fn bits(self) -> u64 {
        match self {
            Self::F64(x) => x.to_bits(),
            Self::U64(n) => n,
        }
    }

    /// The word as a number (integers above 2^53 round).
    pub fn as_f64(self) -> f64 {
        match self {
            Self::F64(x) => x,
            Self::U64(n) => n as f64,
        }
    }
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for u64 {}
    impl Sealed for f64 {}
    impl<const N: usize> Sealed for [f64; N] {}
}

/// A Rust type a sample field can have: `u64`, `f64` or `[f64; N]` (sealed).
pub trait FieldType: Copy + sealed::Sealed {
    /// The field kind.
    const KIND: FieldKind;
    /// Calls `f` with each word, in order.
    fn for_each_word(&self, f: &mut impl FnMut(Word));
    /// Word `index` of the field, `None` past its end.
    fn word(&self, index: usize) -> Option<Word>;
    /// Takes the field's words (bits) from the front of `words`; `None` if there are too few.
    fn from_words(words: &mut impl Iterator<Item = u64>) -> Option<Self>;
}

impl FieldType for u64 {
    const KIND: FieldKind = FieldKind::U64;
    fn for_each_word(&self, f: &mut impl FnMut(Word)) {
        f(Word::U64(*self));
    }
    fn word(&self, index: usize) -> Option<Word> {
        (index == 0).then_some(Word::U64(*self))
    }
    fn from_words(words: &mut impl Iterator<Item = u64>) -> Option<Self> {
        words.next()
    }
}

impl FieldType for f64 {
    const KIND: FieldKind = FieldKind::F64;
    fn for_each_word(&self, f: &mut impl FnMut(Word)) {
        f(Word::F64(*self));
    }
    fn word(&self, index: usize) -> Option<Word> {
        (index == 0).then_some(Word::F64(*self))
    }
    fn from_words(words: &mut impl Iterator<Item = u64>) -> Option<Self> {
        words.next().map(f64::from_bits)
    }
}

impl<const N: usize> FieldType for [f64; N] {
    const KIND: FieldKind = FieldKind::F64Array(N);
    fn for_each_word(&self, f: &mut impl FnMut(Word)) {
        for x in self {
            f(Word::F64(*x));
        }
    }
    fn word(&self, index: usize) -> Option<Word> {
        self.get(index).copied().map(Word::F64)
    }
    fn from_words(words: &mut impl Iterator<Item = u64>) -> Option<Self> {
        let mut values = [0.0; N];
        for x in &mut values {
            *x = f64::from_bits(words.next()?);
        }
        Some(values)
    }
}

/// Defines a sample type from one field list (see the [module documentation](self)).
///
/// ```
/// rsm_ipc::sample_type! {
///     /// A sample made for this example.
///     pub struct Probe as "rsm_hil::Probe.v1" {
///         /// Sequence number.
///         seq: u64 [""],
///         /// A current pair in A.
///         i_dq_a: [f64; 2] ["A"],
///         /// When it was sent, in ns: not compared.
///         t_tx_ns: u64 ["ns", wall_clock],
///     }
/// }
/// use rsm_ipc::{SampleType, Sequenced};
/// let probe = Probe { seq: 3, i_dq_a: [1.0, 2.0], t_tx_ns: 9 };
/// assert_eq!(probe.seq(), 3);
/// assert_eq!(probe.value_bits(), [3, 1.0f64.to_bits(), 2.0f64.to_bits()]);
/// assert_eq!(Probe::FIELDS[1].unit, "A");
/// ```
///
/// Each field is `name: type [unit]` or `name: type [unit, wall_clock]` (a wall-clock
/// instant or duration, left out of `value_bits`), preceded by its doc comment. The first
/// field must be `seq: u64`.
#[macro_export]
macro_rules! sample_type {
    (
        $(#[$attr:meta])*
        $vis:vis struct $name:ident as $type_name:literal {
            $(
                $(#[$fattr:meta])*
                $field:ident : $fty:tt [$unit:literal $(, $flag:ident)?]
            ),+ $(,)?
        }
    ) => {
        $(#[$attr])*
        #[repr(C)]
        #[derive(Debug, Clone, Copy, Default, PartialEq)]
        $vis struct $name {
            $(
                $(#[$fattr])*
                pub $field: $fty,
            )+
        }

        // The layout is the field list, word by word: no padding, no hidden field, `seq` first.
        const _: () = {
            let mut offset = 0;
            $(
                assert!(
                    ::core::mem::offset_of!($name, $field) == offset,
                    concat!(stringify!($name), "::", stringify!($field), " is not at the sum of the sizes before it")
                );
                assert!(
                    ::core::mem::size_of::<$fty>()
                        == 8 * <$fty as $crate::FieldType>::KIND.words()
                );
                offset += ::core::mem::size_of::<$fty>();
            )+
            assert!(
                offset == ::core::mem::size_of::<$name>(),
                concat!(stringify!($name), " is larger than its fields")
            );
            assert!(
                ::core::mem::offset_of!($name, seq) == 0,
                concat!(stringify!($name), ": `seq` must be the first field")
            );
        };

        impl $crate::SampleType for $name {
            const TYPE_NAME: &'static str = $type_name;
            const FIELDS: &'static [$crate::FieldInfo] = &[$(
                $crate::FieldInfo {
                    name: stringify!($field),
                    kind: <$fty as $crate::FieldType>::KIND,
                    unit: $unit,
                    wall_clock: $crate::__sample_wall_clock!($($flag)?),
                },
            )+];

            fn for_each_word(&self, mut f: impl FnMut($crate::Word)) {
                $( $crate::FieldType::for_each_word(&self.$field, &mut f); )+
            }

            #[allow(unused_assignments)]
            fn word(&self, index: usize) -> Option<$crate::Word> {
                let mut first = 0;
                $(
                    let words = <$fty as $crate::FieldType>::KIND.words();
                    if index < first + words {
                        return $crate::FieldType::word(&self.$field, index - first);
                    }
                    first += words;
                )+
                None
            }

            fn from_words(words: impl IntoIterator<Item = u64>) -> Option<Self> {
                let mut words = words.into_iter();
                Some(Self {
                    $( $field: $crate::FieldType::from_words(&mut words)?, )+
                })
            }
        }

        impl $crate::Sequenced for $name {
            fn seq(&self) -> u64 {
                self.seq
            }
        }

        impl $name {
            /// Number of words of [`Self::value_bits`].
            pub const VALUE_WORDS: usize = 0 $(
                + if $crate::__sample_wall_clock!($($flag)?) {
                    0
                } else {
                    <$fty as $crate::FieldType>::KIND.words()
                }
            )+;

            /// The bits of every field except the wall-clock instants and durations, in
            /// field order, `f64` as `f64::to_bits`: what two runs of the same inputs must
            /// repeat exactly (the determinism tests and `simulate`'s record fingerprint
            /// compare them).
            pub fn value_bits(&self) -> [u64; Self::VALUE_WORDS] {
                let mut bits = [0; Self::VALUE_WORDS];
                let mut slots = bits.iter_mut();
                $(
                    if !$crate::__sample_wall_clock!($($flag)?) {
                        $crate::FieldType::for_each_word(&self.$field, &mut |word: $crate::Word| {
                            if let Some(slot) = slots.next() {
                                *slot = word.bits();
                            }
                        });
                    }
                )+
                bits
            }
        }

        $crate::__sample_transport!($name: $($fty),+);
    };
}

/// `wall_clock` -> true, nothing -> false (any other marker does not compile).
#[doc(hidden)]
#[macro_export]
macro_rules! __sample_wall_clock {
    () => {
        false
    };
    (wall_clock) => {
        true
    };
}

/// With the `transport` feature: iceoryx2's `ZeroCopySend` for a sample type, with its
/// versioned type name. (Defined in `rsm-ipc` under the feature, so the feature of `rsm-ipc`
/// decides, wherever the sample type is defined.)
#[cfg(feature = "transport")]
#[doc(hidden)]
#[macro_export]
macro_rules! __sample_transport {
    ($name:ident: $($fty:tt),+) => {
        // SAFETY: what `#[derive(ZeroCopySend)]` checks: the struct is `#[repr(C)]` and every
        // field is `ZeroCopySend` (asserted below; the field types are plain 8-byte words).
        // The type name is the versioned name, which changes with the layout.
        unsafe impl $crate::__private::ZeroCopySend for $name {
            unsafe fn type_name() -> &'static str {
                <$name as $crate::SampleType>::TYPE_NAME
            }
        }

        const _: () = {
            const fn is_zero_copy_send<T: $crate::__private::ZeroCopySend>() {}
            $( is_zero_copy_send::<$fty>(); )+
        };
    };
}

/// Without the `transport` feature: nothing.
#[cfg(not(feature = "transport"))]
#[doc(hidden)]
#[macro_export]
macro_rules! __sample_transport {
    ($($tokens:tt)*) => {};
}
