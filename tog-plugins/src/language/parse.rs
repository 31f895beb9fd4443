//! Rule-based parsing of a free-text instruction into the descriptors of one target.
//!
//! [`Instruction::parse`] never fails: whatever it does not understand ends up in
//! [`Instruction::unknown`], so the caller can say so, and [`Instruction::is_empty`]
//! tells whether anything usable is left.
//!
//! # What is recognised
//!
//! The text is lowercased; apostrophes are dropped ("don't" → "dont"); other punctuation
//! and hyphens split words ("l-shaped" → "l shaped"), and `, ; . ! ? : ( )` also end a
//! clause (see below). Politeness, verbs and function words ("give me", "please", "can
//! you hand me", "pick up", "grab", "the", "a", "on the table", …) are skipped. Then:
//!
//! - **colour**: [`ColourName::from_word`] (synonyms and "-ish" forms); modifiers such as
//!   "light", "dark", "pale", "bright" are understood and dropped ("light blue" → blue).
//! - **category**: [`Category`]'s names, synonyms and plurals (see [`Category`]).
//! - **shape**: "round"/"spherical" → sphere, "long"/"elongated" → elongated,
//!   "square"/"boxy" → box, "hollow"/"concave" → concave, "cylindrical" → cylinder,
//!   "irregular"/"lumpy" → irregular; kept only when no category is given (a category
//!   implies its [`Category::shape_class`]).
//! - **size**: see [`SizeWord`]; comparatives and superlatives ("bigger", "biggest") map
//!   to the same word, since ranking among candidates is the scorer's job.
//! - **spatial**: "on the left", "leftmost", "far left", "second from the left", "the
//!   third one from the right", "closest", "nearest to me", "at the back", "in the
//!   middle", … → [`Spatial`]. An ordinal with no side ("the second box") is reported as
//!   unknown.
//! - **relation**: "next to / beside / by", "near / close to / closest to", "left of",
//!   "right of", "in front of", "behind" followed by a noun phrase → [`Relation`], whose
//!   anchor is parsed like the target. "Behind", "near" and the like with no noun phrase
//!   after them ("the one behind") are spatial instead.
//!
//! # Semantics decided here
//!
//! - **One target.** Later words override earlier ones ("the red, no, the blue one" →
//!   blue), so corrections work; "the red box and the blue ball" keeps the blue ball.
//! - **Negation** ("not", "don't", "non", "except", "other than", "instead of", "rather
//!   than", "anything but") opens a negated phrase that ends at its head noun, at the
//!   end of a clause or at a relation. A colour in it becomes `negated_colour`: "not the
//!   red one, the blue one" and "the blue one, not the red one" are both colour blue,
//!   negated red. A negated phrase that also names a category contrasts on the colour and
//!   shares the category ("not the red cup, the blue one" is a blue, not red, tapered
//!   cup); one that names only a category negates it ("not the mug, the bowl": bowl, not
//!   mug). Size and shape words inside a negated phrase are dropped.
//! - **Spatial phrases describe the target**, wherever they stand ("the cup next to the
//!   ball on the left": the cup is on the left). Only the first spatial phrase and the
//!   first relation are kept; the words of later ones are reported as unknown.
//! - A relation whose anchor ends up with no descriptor ("next to the thing") is dropped.
//! - "Can" is the cylinder synonym unless a pronoun follows ("can you …").

use std::fmt;

use super::colour::ColourName;

/// The object categories of tog-sim's library.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Category {
    /// "box"; also cube, cuboid, carton, brick and a bare "block".
    Box,
    /// "cylinder"; also can, tin, tube, jar.
    Cylinder,
    /// "ball"; also sphere, orb, globe.
    Ball,
    /// "capsule"; also pill.
    Capsule,
    /// "egg"; also oval, ellipsoid, ovoid.
    Egg,
    /// "superquadric"; also superellipsoid, blob.
    Superquadric,
    /// "rounded box"; also rounded cube / block / brick.
    RoundedBox,
    /// "tapered cup"; also cup, beaker, glass, tumbler, frustum, "tapered".
    TaperedCup,
    /// "chamfered box"; also bevelled box, "chamfered".
    ChamferedBox,
    /// "puck"; also disc, disk, rounded cylinder.
    Puck,
    /// "mug" (its own category, not a cup).
    Mug,
    /// "bowl"; also dish, basin.
    Bowl,
    /// "bottle"; also flask.
    Bottle,
    /// "L block"; also "l-shaped block", "l shape", "l piece".
    LBlock,
    /// "T block"; also "t-shaped block", "t shape", "t piece".
    TBlock,
    /// "banana".
    Banana,
    /// "rock"; also stone, pebble, boulder.
    Rock,
}

impl Category {
    /// Every category, in declaration order.
    pub const ALL: [Category; 17] = [
        Self::Box,
        Self::Cylinder,
        Self::Ball,
        Self::Capsule,
        Self::Egg,
        Self::Superquadric,
        Self::RoundedBox,
        Self::TaperedCup,
        Self::ChamferedBox,
        Self::Puck,
        Self::Mug,
        Self::Bowl,
        Self::Bottle,
        Self::LBlock,
        Self::TBlock,
        Self::Banana,
        Self::Rock,
    ];

    /// The category string exactly as tog-sim's object library spells it.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Box => "box",
            Self::Cylinder => "cylinder",
            Self::Ball => "ball",
            Self::Capsule => "capsule",
            Self::Egg => "egg",
            Self::Superquadric => "superquadric",
            Self::RoundedBox => "rounded box",
            Self::TaperedCup => "tapered cup",
            Self::ChamferedBox => "chamfered box",
            Self::Puck => "puck",
            Self::Mug => "mug",
            Self::Bowl => "bowl",
            Self::Bottle => "bottle",
            Self::LBlock => "L block",
            Self::TBlock => "T block",
            Self::Banana => "banana",
            Self::Rock => "rock",
        }
    }

    /// The category whose [`as_str`](Self::as_str) is `name`, ignoring case.
    pub fn from_name(name: &str) -> Option<Category> {
        Self::ALL
            .into_iter()
            .find(|c| c.as_str().eq_ignore_ascii_case(name.trim()))
    }

    /// The coarse shape a geometric classifier would see for this category.
    ///
    /// - box, rounded box, chamfered box → [`ShapeClass::Box`];
    /// - cylinder, puck (flat), bottle (the body dominates the neck) and tapered cup →
    ///   [`ShapeClass::Cylinder`]: tog-sim's tapered cup is a *solid* frustum (one
    ///   convex hull), so the camera sees a slightly conical cylinder, not a cavity;
    /// - ball, egg (an ellipsoid whose axes differ by at most about 1.7×) →
    ///   [`ShapeClass::Sphere`];
    /// - capsule, banana → [`ShapeClass::Elongated`];
    /// - mug, bowl (open vessels) → [`ShapeClass::Concave`];
    /// - superquadric, L block, T block, rock → [`ShapeClass::Irregular`].
    pub fn shape_class(self) -> ShapeClass {
        match self {
            Self::Box | Self::RoundedBox | Self::ChamferedBox => ShapeClass::Box,
            Self::Cylinder | Self::Puck | Self::Bottle | Self::TaperedCup => ShapeClass::Cylinder,
            Self::Ball | Self::Egg => ShapeClass::Sphere,
            Self::Capsule | Self::Banana => ShapeClass::Elongated,
            Self::Mug | Self::Bowl => ShapeClass::Concave,
            Self::Superquadric | Self::LBlock | Self::TBlock | Self::Rock => ShapeClass::Irregular,
        }
    }
}

impl fmt::Display for Category {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Coarse shape classes that geometry alone can tell apart.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ShapeClass {
    /// Cuboids.
    Box,
    /// Upright or flat cylinders.
    Cylinder,
    /// Spheres and near-spheres.
    Sphere,
    /// One axis much longer than the others.
    Elongated,
    /// Open vessels: mugs, bowls.
    Concave,
    /// Anything else: composite or random shapes.
    Irregular,
}

/// A size adjective; comparatives and superlatives map to the same word.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum SizeWord {
    /// big, large, huge, giant.
    Big,
    /// small, little, tiny, mini.
    Small,
    /// tall, high.
    Tall,
    /// short, low, flat.
    Short,
    /// wide, fat, broad, thick.
    Wide,
    /// thin, narrow, slim, skinny, slender.
    Thin,
}

/// Where in the scene, as seen from the camera.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Side {
    /// Towards the image's left.
    Left,
    /// Towards the image's right.
    Right,
    /// Nearest to the camera (front, near, closest, "to me").
    Front,
    /// Farthest from the camera (back, far, behind).
    Back,
    /// In the middle, centre.
    Middle,
}

/// A spatial selection of the target: the `ordinal`-th object counted from `side`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Spatial {
    /// The side counted from.
    pub side: Side,
    /// 1-based rank from that side (1 = leftmost for [`Side::Left`]).
    pub ordinal: usize,
}

/// How the target relates to an anchor object.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum RelationKind {
    /// Next to, beside, by: touching or adjacent.
    NextTo,
    /// Near, close to, closest to: small distance.
    Near,
    /// Left of the anchor in the image.
    LeftOf,
    /// Right of the anchor in the image.
    RightOf,
    /// Between the anchor and the camera.
    InFrontOf,
    /// Behind the anchor, seen from the camera.
    Behind,
}

/// The target relative to another object ("behind the mug").
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct Relation {
    /// The relation.
    pub kind: RelationKind,
    /// The object it is relative to.
    pub anchor: Box<NounPhrase>,
}

/// The descriptors of one object: shared by the target and a relation's anchor.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct NounPhrase {
    /// Colour it has.
    pub colour: Option<ColourName>,
    /// Colour it must not have ("not the red one").
    pub negated_colour: Option<ColourName>,
    /// Category it has.
    pub category: Option<Category>,
    /// Category it must not have ("not the mug").
    pub negated_category: Option<Category>,
    /// Shape class, only when no category is given ("the round one").
    pub shape: Option<ShapeClass>,
    /// Size adjective.
    pub size: Option<SizeWord>,
}

impl NounPhrase {
    /// No descriptor at all ("the thing").
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }
}

/// A parsed instruction: one target with optional spatial selection and relation.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Instruction {
    /// The target's own descriptors.
    pub target: NounPhrase,
    /// Where the target is in the scene.
    pub spatial: Option<Spatial>,
    /// The target relative to another object.
    pub relation: Option<Relation>,
    /// Content words that were not understood, in order of appearance, without repeats.
    pub unknown: Vec<String>,
}

impl Instruction {
    /// Parses free text; never fails (see the [module docs](self)).
    pub fn parse(text: &str) -> Instruction {
        let tokens = tokenise(text);
        Parser::new(&tokens).run()
    }

    /// Nothing usable was extracted: no descriptor, spatial phrase or relation.
    pub fn is_empty(&self) -> bool {
        self.target.is_empty() && self.spatial.is_none() && self.relation.is_none()
    }
}

#[derive(Clone, Debug, PartialEq, Eq)]
enum Token {
    Word(String),
    /// End of a clause: `, ; . ! ? : ( )`.
    Break,
}

fn tokenise(text: &str) -> Vec<Token> {
    let mut tokens = Vec::new();
    let mut word = String::new();
    let flush = |word: &mut String, tokens: &mut Vec<Token>| {
        if !word.is_empty() {
            tokens.push(Token::Word(std::mem::take(word)));
        }
    };
    for ch in text.chars().flat_map(char::to_lowercase) {
        match ch {
            c if c.is_alphanumeric() => word.push(c),
            '\'' | '\u{2018}' | '\u{2019}' | '`' => {}
            ',' | ';' | '.' | '!' | '?' | ':' | '(' | ')' => {
                flush(&mut word, &mut tokens);
                if tokens.last().is_some_and(|t| *t != Token::Break) {
                    tokens.push(Token::Break);
                }
            }
            _ => flush(&mut word, &mut tokens),
        }
    }
    flush(&mut word, &mut tokens);
    tokens
}

/// Words skipped before a noun phrase.
const DETERMINERS: &[&str] = &[
    "the", "a", "an", "that", "this", "these", "those", "my", "your", "our", "its",
];

/// Politeness, verbs and function words: understood and ignored.
const STOP_WORDS: &[&str] = &[
    // determiners, pronouns, copulas
    "the", "a", "an", "that", "this", "these", "those", "my", "your", "our", "its", "it", "me", "i",
    "you", "u", "we", "us", "is", "are", "be", "was", "which", "who", "what", "there", "here",
    "some", "any", "id", "im", "ill", "lets", "let", // politeness, fillers
    "please", "pls", "plz", "kindly", "thanks", "thank", "hey", "hi", "hello", "ok", "okay", "now",
    "just", "also", "too", "then", "yes", "no", "actually", "mean", "instead", "again", "very",
    "really", "quite", "exactly", "robot", "over", // verbs
    "give", "gimme", "hand", "pass", "pick", "up", "grab", "get", "take", "fetch", "bring",
    "select", "choose", "point", "show", "find", "lift", "hold", "want", "need", "like", "would",
    "could", "can", "will", "may", "might", "should", "do", "go", "have", "move", "put", "look",
    "see", // prepositions and conjunctions outside the phrases below
    "of", "to", "on", "at", "in", "from", "with", "and", "or", "for", "as", "one",
    // descriptor glue ("ball shaped", "red coloured", "left hand side", "on the table")
    "shaped", "shape", "coloured", "colored", "colour", "color", "sized", "size", "looking", "kind",
    "sort", "type", "side", "table", "most", "away",
];

/// Colour modifiers: understood, dropped.
const COLOUR_MODIFIERS: &[&str] = &[
    "light", "dark", "pale", "bright", "deep", "lighter", "darker", "brighter", "pastel", "neon",
    "hot", "sky", "baby", "vivid", "dull",
];

/// Generic head nouns: end a negated phrase, carry no descriptor.
const GENERIC_NOUNS: &[&str] = &[
    "object",
    "objects",
    "thing",
    "things",
    "item",
    "items",
    "one",
    "ones",
    "piece",
    "pieces",
    "shape",
    "shapes",
    "toy",
    "toys",
    "something",
    "anything",
    "everything",
    "stuff",
    "target",
];

/// Whether `text` has a generic head noun ("the object", "that thing", "this one"): it
/// names some object without describing it, so in a scene of one object it is grounded,
/// and in a scene of several it is ambiguous rather than not understood.
pub fn has_generic_noun(text: &str) -> bool {
    text.split(|c: char| !c.is_alphanumeric())
        .any(|w| GENERIC_NOUNS.contains(&w.to_lowercase().as_str()))
}

/// Words referring to the viewer: "nearest to me", "closest to the camera".
const SELF_REFERENCES: &[&str] = &[
    "me", "you", "us", "camera", "robot", "viewer", "here", "myself", "yourself",
];

/// Nouns that, after "rounded"/"chamfered", name a box.
const BOX_NOUNS: &[&str] = &[
    "box", "boxes", "cube", "cubes", "cuboid", "cuboids", "block", "blocks", "brick", "bricks",
];

/// Nouns that, after "l"/"t" (and "shaped"), name an L or T block.
const BAR_NOUNS: &[&str] = &[
    "block", "blocks", "brick", "bricks", "piece", "pieces", "bar", "bars", "beam", "beams",
];

fn single_word_category(word: &str) -> Option<Category> {
    let lookup = |w: &str| {
        Some(match w {
            "box" | "cube" | "cuboid" | "carton" | "block" | "brick" | "crate" => Category::Box,
            "cylinder" | "can" | "tin" | "tube" | "jar" => Category::Cylinder,
            "ball" | "sphere" | "orb" | "globe" => Category::Ball,
            "capsule" | "pill" => Category::Capsule,
            "egg" | "oval" | "ellipsoid" | "ovoid" => Category::Egg,
            "superquadric" | "superellipsoid" | "blob" => Category::Superquadric,
            "cup" | "beaker" | "glass" | "tumbler" | "frustum" | "tapered" => Category::TaperedCup,
            "chamfered" | "bevelled" | "beveled" => Category::ChamferedBox,
            "puck" | "disc" | "disk" => Category::Puck,
            "mug" => Category::Mug,
            "bowl" | "dish" | "basin" => Category::Bowl,
            "bottle" | "flask" => Category::Bottle,
            "lblock" => Category::LBlock,
            "tblock" => Category::TBlock,
            "banana" => Category::Banana,
            "rock" | "stone" | "pebble" | "boulder" => Category::Rock,
            _ => return None,
        })
    };
    lookup(word)
        .or_else(|| word.strip_suffix("es").and_then(lookup))
        .or_else(|| word.strip_suffix('s').and_then(lookup))
}

fn size_word(word: &str) -> Option<SizeWord> {
    Some(match word {
        "big" | "bigger" | "biggest" | "large" | "larger" | "largest" | "huge" | "huger"
        | "hugest" | "giant" | "enormous" => SizeWord::Big,
        "small" | "smaller" | "smallest" | "little" | "littlest" | "tiny" | "tinier"
        | "tiniest" | "mini" => SizeWord::Small,
        "tall" | "taller" | "tallest" | "high" | "higher" | "highest" => SizeWord::Tall,
        "short" | "shorter" | "shortest" | "low" | "lower" | "lowest" | "flat" | "flatter"
        | "flattest" => SizeWord::Short,
        "wide" | "wider" | "widest" | "fat" | "fatter" | "fattest" | "broad" | "broader"
        | "broadest" | "thick" | "thicker" | "thickest" => SizeWord::Wide,
        "thin" | "thinner" | "thinnest" | "narrow" | "narrower" | "narrowest" | "slim"
        | "slimmer" | "slimmest" | "skinny" | "skinnier" | "skinniest" | "slender" => {
            SizeWord::Thin
        }
        _ => return None,
    })
}

fn shape_word(word: &str) -> Option<ShapeClass> {
    Some(match word {
        "round" | "rounded" | "spherical" => ShapeClass::Sphere,
        "long" | "longer" | "longest" | "elongated" | "elongate" | "oblong" => {
            ShapeClass::Elongated
        }
        "square" | "boxy" | "cubic" | "cubical" | "rectangular" | "cuboidal" => ShapeClass::Box,
        "hollow" | "concave" => ShapeClass::Concave,
        "cylindrical" | "tubular" => ShapeClass::Cylinder,
        "irregular" | "lumpy" | "bumpy" | "odd" | "weird" => ShapeClass::Irregular,
        _ => return None,
    })
}

fn ordinal_word(word: &str) -> Option<usize> {
    let n = match word {
        "first" => 1,
        "second" => 2,
        "third" => 3,
        "fourth" => 4,
        "fifth" => 5,
        "sixth" => 6,
        "seventh" => 7,
        "eighth" => 8,
        "ninth" => 9,
        "tenth" => 10,
        _ => {
            let digits = ["st", "nd", "rd", "th"]
                .into_iter()
                .find_map(|s| word.strip_suffix(s))?;
            digits.parse::<usize>().ok()?
        }
    };
    (n >= 1).then_some(n)
}

fn side_word(word: &str) -> Option<Side> {
    Some(match word {
        "left" => Side::Left,
        "right" => Side::Right,
        "front" => Side::Front,
        "back" | "rear" => Side::Back,
        "middle" | "centre" | "center" | "central" | "centermost" | "centremost" | "midmost" => {
            Side::Middle
        }
        _ => return None,
    })
}

/// Which noun phrase descriptors go to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Mode {
    Target,
    Anchor,
    /// Inside a second relation's anchor: words are reported as unknown.
    Ignored,
}

/// A noun phrase being built, with the category a contrastive negation lends it.
#[derive(Default)]
struct Phrase {
    np: NounPhrase,
    inherited_category: Option<Category>,
}

impl Phrase {
    fn finish(mut self) -> NounPhrase {
        if self.np.category.is_none() {
            self.np.category = self.inherited_category;
        }
        if self.np.category.is_some() {
            self.np.shape = None;
        }
        self.np
    }
}

/// An open negated phrase ("not the red cup").
#[derive(Default)]
struct Negation {
    colour: Option<ColourName>,
    category: Option<Category>,
}

struct Parser<'t> {
    tokens: &'t [Token],
    mode: Mode,
    target: Phrase,
    relation: Option<(RelationKind, Vec<String>, Phrase)>,
    spatial: Option<Spatial>,
    negation: Option<Negation>,
    pending_ordinal: Option<(usize, String)>,
    unknown: Vec<String>,
}

impl<'t> Parser<'t> {
    fn new(tokens: &'t [Token]) -> Self {
        Self {
            tokens,
            mode: Mode::Target,
            target: Phrase::default(),
            relation: None,
            spatial: None,
            negation: None,
            pending_ordinal: None,
            unknown: Vec::new(),
        }
    }

    fn word(&self, j: usize) -> Option<&'t str> {
        match self.tokens.get(j)? {
            Token::Word(w) => Some(w.as_str()),
            Token::Break => None,
        }
    }

    fn words(&self, from: usize, to: usize) -> Vec<String> {
        (from..to)
            .filter_map(|j| self.word(j))
            .map(str::to_owned)
            .collect()
    }

    fn skip_determiners(&self, mut j: usize) -> usize {
        while self.word(j).is_some_and(|w| DETERMINERS.contains(&w)) {
            j += 1;
        }
        j
    }

    /// "[the] me / you / camera / robot …" at `j`: the index after it.
    fn self_reference(&self, j: usize) -> Option<usize> {
        let k = self.skip_determiners(j);
        self.word(k)
            .filter(|w| SELF_REFERENCES.contains(w))
            .map(|_| k + 1)
    }

    /// Whether a noun phrase (not the viewer) starts at `j`.
    fn starts_noun_phrase(&self, j: usize) -> bool {
        if self.self_reference(j).is_some() {
            return false;
        }
        let k = self.skip_determiners(j);
        let Some(w) = self.word(k) else {
            return false;
        };
        k > j
            || ColourName::from_word(w).is_some()
            || COLOUR_MODIFIERS.contains(&w)
            || self.category_at(k).is_some()
            || GENERIC_NOUNS.contains(&w)
            || size_word(w).is_some()
            || shape_word(w).is_some()
    }

    /// A relation trigger at `i` followed by a noun phrase: its kind and where the
    /// anchor starts.
    fn relation_at(&self, i: usize) -> Option<(RelationKind, usize)> {
        let w = self.word(i)?;
        let next = |j: usize| self.word(j);
        let (kind, anchor) = match w {
            "next" if next(i + 1) == Some("to") => (RelationKind::NextTo, i + 2),
            "beside" | "besides" | "alongside" | "by" => (RelationKind::NextTo, i + 1),
            "near" | "close" | "nearer" | "closer" | "nearest" | "closest" => {
                if next(i + 1) == Some("to") {
                    (RelationKind::Near, i + 2)
                } else if next(i + 1).is_some_and(|w| DETERMINERS.contains(&w)) {
                    (RelationKind::Near, i + 1)
                } else {
                    return None;
                }
            }
            "behind" | "beyond" => (RelationKind::Behind, i + 1),
            _ => {
                // [to|on|at|in] [the] (left|right|front|back) [hand] [side] of
                let mut j = i;
                if matches!(w, "to" | "on" | "at" | "in") {
                    j = self.skip_determiners(j + 1);
                }
                let kind = match next(j)? {
                    "left" => RelationKind::LeftOf,
                    "right" => RelationKind::RightOf,
                    "front" => RelationKind::InFrontOf,
                    "back" | "rear" => RelationKind::Behind,
                    _ => return None,
                };
                j += 1;
                while matches!(next(j), Some("hand" | "side")) {
                    j += 1;
                }
                if next(j) != Some("of") {
                    return None;
                }
                (kind, j + 1)
            }
        };
        self.starts_noun_phrase(anchor).then_some((kind, anchor))
    }

    /// A spatial phrase at `i` (relations already ruled out): its side and the index
    /// after it.
    fn spatial_at(&self, i: usize) -> Option<(Side, usize)> {
        let w = self.word(i)?;
        let next = |j: usize| self.word(j);
        let skip_side_glue = |mut j: usize| {
            while matches!(next(j), Some("hand" | "side" | "most")) {
                j += 1;
            }
            j
        };
        match w {
            "leftmost" => Some((Side::Left, i + 1)),
            "rightmost" => Some((Side::Right, i + 1)),
            "frontmost" | "foremost" => Some((Side::Front, i + 1)),
            "backmost" | "rearmost" | "hindmost" => Some((Side::Back, i + 1)),
            "most" => {
                let side = next(i + 1).and_then(side_word)?;
                Some((side, i + 2))
            }
            "far" | "furthest" | "farthest" | "further" | "farther" | "extreme" => {
                // far left, furthest to the left
                let mut j = i + 1;
                if next(j) == Some("to") {
                    j = self.skip_determiners(j + 1);
                }
                if let Some(side @ (Side::Left | Side::Right)) = next(j).and_then(side_word) {
                    return Some((side, skip_side_glue(j + 1)));
                }
                if w == "extreme" {
                    return None;
                }
                let mut j = i + 1;
                if next(j) == Some("away") {
                    j += 1;
                }
                if next(j) == Some("from") {
                    j = self.self_reference(j + 1).unwrap_or(j);
                }
                Some((Side::Back, j))
            }
            "nearest" | "closest" | "near" | "close" | "nearer" | "closer" => {
                let j = if next(i + 1) == Some("to") {
                    self.self_reference(i + 2).unwrap_or(i + 2)
                } else {
                    self.self_reference(i + 1).unwrap_or(i + 1)
                };
                Some((Side::Front, j))
            }
            "next" if next(i + 1) == Some("to") => {
                let j = self.self_reference(i + 2)?;
                Some((Side::Front, j))
            }
            "behind" => Some((Side::Back, i + 1)),
            "from" | "on" | "to" | "at" | "in" | "towards" | "toward" => {
                let j = self.skip_determiners(i + 1);
                let side = next(j).and_then(side_word)?;
                Some((side, skip_side_glue(j + 1)))
            }
            _ => {
                let side = side_word(w)?;
                Some((side, skip_side_glue(i + 1)))
            }
        }
    }

    /// A negation trigger at `i`: the index after it.
    fn negation_at(&self, i: usize) -> Option<usize> {
        let w = self.word(i)?;
        let next = self.word(i + 1);
        match w {
            "not" | "dont" | "non" | "never" | "except" | "excluding" | "isnt" | "arent"
            | "nor" => Some(i + 1),
            "other" | "rather" if next == Some("than") => Some(i + 2),
            "apart" if next == Some("from") => Some(i + 2),
            "instead" if next == Some("of") => Some(i + 2),
            "but"
                if i > 0
                    && self.word(i - 1).is_some_and(|p| {
                        matches!(p, "anything" | "everything" | "any" | "all")
                    }) =>
            {
                Some(i + 1)
            }
            _ => None,
        }
    }

    /// A category (one or more words) at `i`: it and the index after it.
    fn category_at(&self, i: usize) -> Option<(Category, usize)> {
        let w = self.word(i)?;
        let next = |j: usize| self.word(j);
        let is = |j: usize, set: &[&str]| next(j).is_some_and(|w| set.contains(&w));
        match w {
            "l" | "t" => {
                let mut j = i + 1;
                if matches!(next(j), Some("shaped" | "shape")) {
                    j += 1;
                }
                if is(j, BAR_NOUNS) {
                    j += 1;
                }
                let category = if w == "l" {
                    Category::LBlock
                } else {
                    Category::TBlock
                };
                (j > i + 1).then_some((category, j))
            }
            "lshaped" | "lshape" => {
                Some((Category::LBlock, i + 1 + usize::from(is(i + 1, BAR_NOUNS))))
            }
            "tshaped" | "tshape" => {
                Some((Category::TBlock, i + 1 + usize::from(is(i + 1, BAR_NOUNS))))
            }
            "rounded" if is(i + 1, BOX_NOUNS) => Some((Category::RoundedBox, i + 2)),
            "rounded" if is(i + 1, &["cylinder", "cylinders"]) => Some((Category::Puck, i + 2)),
            "chamfered" | "bevelled" | "beveled" if is(i + 1, BOX_NOUNS) => {
                Some((Category::ChamferedBox, i + 2))
            }
            "tapered"
                if single_word_category(next(i + 1).unwrap_or(""))
                    .is_some_and(|c| matches!(c, Category::TaperedCup | Category::Cylinder)) =>
            {
                Some((Category::TaperedCup, i + 2))
            }
            // "can you …" is a modal verb, not a tin can
            "can" | "cans" if is(i + 1, &["you", "u", "i", "we", "someone", "somebody"]) => None,
            _ => single_word_category(w).map(|c| (c, i + 1)),
        }
    }

    fn phrase(&mut self) -> &mut Phrase {
        match (&mut self.relation, self.mode) {
            (Some((_, _, anchor)), Mode::Anchor) => anchor,
            _ => &mut self.target,
        }
    }

    /// Closes an open negated phrase onto the current noun phrase.
    fn end_negation(&mut self) {
        let Some(negation) = self.negation.take() else {
            return;
        };
        let phrase = self.phrase();
        match (negation.colour, negation.category) {
            (Some(colour), category) => {
                phrase.np.negated_colour = Some(colour);
                if category.is_some() {
                    phrase.inherited_category = category;
                }
            }
            (None, Some(category)) => phrase.np.negated_category = Some(category),
            (None, None) => {}
        }
    }

    fn end_clause(&mut self) {
        self.end_negation();
        self.mode = Mode::Target;
    }

    fn set_spatial(&mut self, side: Side, words: Vec<String>) {
        if self.spatial.is_some() {
            self.unknown.extend(words);
            return;
        }
        let ordinal = self.pending_ordinal.take().map_or(1, |(n, _)| n);
        self.spatial = Some(Spatial { side, ordinal });
    }

    fn run(mut self) -> Instruction {
        let mut i = 0;
        while i < self.tokens.len() {
            let Some(w) = self.word(i) else {
                self.end_clause();
                i += 1;
                continue;
            };
            if self.mode == Mode::Ignored {
                if !STOP_WORDS.contains(&w) && !DETERMINERS.contains(&w) {
                    self.unknown.push(w.to_owned());
                }
                i += 1;
                continue;
            }
            if let Some((kind, anchor)) = self.relation_at(i) {
                self.end_negation();
                let trigger = self.words(i, anchor);
                if self.relation.is_some() {
                    self.unknown.extend(trigger);
                    self.mode = Mode::Ignored;
                } else {
                    self.relation = Some((kind, trigger, Phrase::default()));
                    self.mode = Mode::Anchor;
                }
                i = anchor;
                continue;
            }
            if let Some((side, next)) = self.spatial_at(i) {
                let words = self.words(i, next);
                self.set_spatial(side, words);
                i = next;
                continue;
            }
            if let Some(n) = ordinal_word(w) {
                if let Some((_, previous)) = self.pending_ordinal.replace((n, w.to_owned())) {
                    self.unknown.push(previous);
                }
                i += 1;
                continue;
            }
            if let Some(next) = self.negation_at(i) {
                self.end_negation();
                self.negation = Some(Negation::default());
                i = next;
                continue;
            }
            if let Some((category, next)) = self.category_at(i) {
                match &mut self.negation {
                    Some(negation) => negation.category = Some(category),
                    None => self.phrase().np.category = Some(category),
                }
                self.end_negation();
                i = next;
                continue;
            }
            i += 1;
            if GENERIC_NOUNS.contains(&w) {
                self.end_negation();
            } else if let Some(colour) = ColourName::from_word(w) {
                match &mut self.negation {
                    Some(negation) => negation.colour = Some(colour),
                    None => self.phrase().np.colour = Some(colour),
                }
            } else if let Some(size) = size_word(w) {
                if self.negation.is_none() {
                    self.phrase().np.size = Some(size);
                }
            } else if let Some(shape) = shape_word(w) {
                if self.negation.is_none() {
                    self.phrase().np.shape = Some(shape);
                }
            } else if w == "but" {
                // "not the red one but the blue one"
                self.end_negation();
            } else if !COLOUR_MODIFIERS.contains(&w) && !STOP_WORDS.contains(&w) {
                self.unknown.push(w.to_owned());
            }
        }
        self.finish()
    }

    fn finish(mut self) -> Instruction {
        self.end_negation();
        if let Some((_, word)) = self.pending_ordinal.take() {
            self.unknown.push(word);
        }
        let relation = self.relation.and_then(|(kind, _, anchor)| {
            let anchor = anchor.finish();
            (!anchor.is_empty()).then(|| Relation {
                kind,
                anchor: Box::new(anchor),
            })
        });
        let mut unknown: Vec<String> = Vec::new();
        for w in self.unknown {
            if !unknown.contains(&w) {
                unknown.push(w);
            }
        }
        Instruction {
            target: self.target.finish(),
            spatial: self.spatial,
            relation,
            unknown,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use Category as C;
    use ColourName as Col;

    fn np() -> NounPhrase {
        NounPhrase::default()
    }

    impl NounPhrase {
        fn colour(mut self, c: ColourName) -> Self {
            self.colour = Some(c);
            self
        }
        fn not_colour(mut self, c: ColourName) -> Self {
            self.negated_colour = Some(c);
            self
        }
        fn cat(mut self, c: Category) -> Self {
            self.category = Some(c);
            self
        }
        fn not_cat(mut self, c: Category) -> Self {
            self.negated_category = Some(c);
            self
        }
        fn shape(mut self, s: ShapeClass) -> Self {
            self.shape = Some(s);
            self
        }
        fn size(mut self, s: SizeWord) -> Self {
            self.size = Some(s);
            self
        }
    }

    fn ins(target: NounPhrase) -> Instruction {
        Instruction {
            target,
            ..Instruction::default()
        }
    }

    impl Instruction {
        fn at(mut self, side: Side, ordinal: usize) -> Self {
            self.spatial = Some(Spatial { side, ordinal });
            self
        }
        fn rel(mut self, kind: RelationKind, anchor: NounPhrase) -> Self {
            self.relation = Some(Relation {
                kind,
                anchor: Box::new(anchor),
            });
            self
        }
        fn unknown(mut self, words: &[&str]) -> Self {
            self.unknown = words.iter().map(|w| w.to_string()).collect();
            self
        }
    }

    #[test]
    fn instruction_table() {
        use RelationKind as R;
        use ShapeClass as Sh;
        use Side::*;
        use SizeWord as Sz;
        let cases: Vec<(&str, Instruction)> = vec![
            // colour and category
            (
                "give me the yellow bottle",
                ins(np().colour(Col::Yellow).cat(C::Bottle)),
            ),
            (
                "Please pick up the BLUE box.",
                ins(np().colour(Col::Blue).cat(C::Box)),
            ),
            ("the cup", ins(np().cat(C::TaperedCup))),
            ("the mug", ins(np().cat(C::Mug))),
            ("the banana please", ins(np().cat(C::Banana))),
            (
                "gimme the teal can",
                ins(np().colour(Col::Cyan).cat(C::Cylinder)),
            ),
            (
                "can you hand me the grey tin?",
                ins(np().colour(Col::Grey).cat(C::Cylinder)),
            ),
            ("hand me the l-shaped block", ins(np().cat(C::LBlock))),
            ("the T block", ins(np().cat(C::TBlock))),
            (
                "grab the pink L shape",
                ins(np().colour(Col::Pink).cat(C::LBlock)),
            ),
            ("the rounded box", ins(np().cat(C::RoundedBox))),
            ("the chamfered cube", ins(np().cat(C::ChamferedBox))),
            ("that tapered cup", ins(np().cat(C::TaperedCup))),
            (
                "the violet sphere",
                ins(np().colour(Col::Purple).cat(C::Ball)),
            ),
            ("the white disc", ins(np().colour(Col::White).cat(C::Puck))),
            (
                "could you get me the little pebble",
                ins(np().size(Sz::Small).cat(C::Rock)),
            ),
            (
                "the reddish blob",
                ins(np().colour(Col::Red).cat(C::Superquadric)),
            ),
            ("i'd like the oval", ins(np().cat(C::Egg))),
            ("the pill", ins(np().cat(C::Capsule))),
            (
                "the light green dish",
                ins(np().colour(Col::Green).cat(C::Bowl)),
            ),
            ("one of the bananas", ins(np().cat(C::Banana))),
            ("the carton", ins(np().cat(C::Box))),
            ("a block", ins(np().cat(C::Box))),
            // size
            (
                "the biggest blue box",
                ins(np().size(Sz::Big).colour(Col::Blue).cat(C::Box)),
            ),
            (
                "the tallest bottle",
                ins(np().size(Sz::Tall).cat(C::Bottle)),
            ),
            (
                "a thinner cylinder",
                ins(np().size(Sz::Thin).cat(C::Cylinder)),
            ),
            ("the wide bowl", ins(np().size(Sz::Wide).cat(C::Bowl))),
            ("the short one", ins(np().size(Sz::Short))),
            // shape without a category
            ("the round one", ins(np().shape(Sh::Sphere))),
            (
                "something long and yellow",
                ins(np().shape(Sh::Elongated).colour(Col::Yellow)),
            ),
            (
                "the hollow orange thing",
                ins(np().shape(Sh::Concave).colour(Col::Orange)),
            ),
            ("the boxy item", ins(np().shape(Sh::Box))),
            ("the round box", ins(np().cat(C::Box))),
            // spatial
            (
                "the red one on the left",
                ins(np().colour(Col::Red)).at(Left, 1),
            ),
            ("second from the right", ins(np()).at(Right, 2)),
            ("the third one from the left", ins(np()).at(Left, 3)),
            (
                "the 2nd cup from the right",
                ins(np().cat(C::TaperedCup)).at(Right, 2),
            ),
            ("the rightmost object", ins(np()).at(Right, 1)),
            ("the left-most mug", ins(np().cat(C::Mug)).at(Left, 1)),
            (
                "the ball on the far right",
                ins(np().cat(C::Ball)).at(Right, 1),
            ),
            ("the closest one", ins(np()).at(Front, 1)),
            ("the box nearest to me", ins(np().cat(C::Box)).at(Front, 1)),
            (
                "the bottle closest to the camera",
                ins(np().cat(C::Bottle)).at(Front, 1),
            ),
            ("the one at the back", ins(np()).at(Back, 1)),
            ("the farthest rock", ins(np().cat(C::Rock)).at(Back, 1)),
            ("the egg in the middle", ins(np().cat(C::Egg)).at(Middle, 1)),
            ("the one in front", ins(np()).at(Front, 1)),
            (
                "the cylinder behind",
                ins(np().cat(C::Cylinder)).at(Back, 1),
            ),
            ("second leftmost puck", ins(np().cat(C::Puck)).at(Left, 2)),
            // relations
            (
                "the thing next to the green ball",
                ins(np()).rel(R::NextTo, np().colour(Col::Green).cat(C::Ball)),
            ),
            (
                "pick up the small purple cylinder behind the mug",
                ins(np().size(Sz::Small).colour(Col::Purple).cat(C::Cylinder))
                    .rel(R::Behind, np().cat(C::Mug)),
            ),
            (
                "the box near the bowl",
                ins(np().cat(C::Box)).rel(R::Near, np().cat(C::Bowl)),
            ),
            (
                "the egg beside the big red cube",
                ins(np().cat(C::Egg))
                    .rel(R::NextTo, np().size(Sz::Big).colour(Col::Red).cat(C::Box)),
            ),
            (
                "the cup to the left of the banana",
                ins(np().cat(C::TaperedCup)).rel(R::LeftOf, np().cat(C::Banana)),
            ),
            (
                "the ball right of the white bottle",
                ins(np().cat(C::Ball)).rel(R::RightOf, np().colour(Col::White).cat(C::Bottle)),
            ),
            (
                "the rock in front of the tall one",
                ins(np().cat(C::Rock)).rel(R::InFrontOf, np().size(Sz::Tall)),
            ),
            (
                "the one closest to the yellow capsule",
                ins(np()).rel(R::Near, np().colour(Col::Yellow).cat(C::Capsule)),
            ),
            (
                "the orange one by the round thing on the right",
                ins(np().colour(Col::Orange))
                    .at(Right, 1)
                    .rel(R::NextTo, np().shape(Sh::Sphere)),
            ),
            (
                "the mug behind the box, the blue one",
                ins(np().cat(C::Mug).colour(Col::Blue)).rel(R::Behind, np().cat(C::Box)),
            ),
            // negation
            (
                "not the red one, the blue one",
                ins(np().colour(Col::Blue).not_colour(Col::Red)),
            ),
            (
                "the blue one, not the red one",
                ins(np().colour(Col::Blue).not_colour(Col::Red)),
            ),
            (
                "not the red cup, the blue one",
                ins(np()
                    .colour(Col::Blue)
                    .not_colour(Col::Red)
                    .cat(C::TaperedCup)),
            ),
            (
                "not the mug, the bowl",
                ins(np().cat(C::Bowl).not_cat(C::Mug)),
            ),
            (
                "don't take the green ball",
                ins(np().not_colour(Col::Green).cat(C::Ball)),
            ),
            ("anything but the pink one", ins(np().not_colour(Col::Pink))),
            (
                "the box that is not yellow",
                ins(np().cat(C::Box).not_colour(Col::Yellow)),
            ),
            (
                "the ball next to the box that isn't red",
                ins(np().cat(C::Ball)).rel(R::NextTo, np().cat(C::Box).not_colour(Col::Red)),
            ),
            // corrections, unknown words, nothing usable
            ("the red, no, the blue one", ins(np().colour(Col::Blue))),
            (
                "flurble the wibble",
                ins(np()).unknown(&["flurble", "wibble"]),
            ),
            (
                "the shiny red box",
                ins(np().colour(Col::Red).cat(C::Box)).unknown(&["shiny"]),
            ),
            ("the second box", ins(np().cat(C::Box)).unknown(&["second"])),
            (
                "the cup behind the wibble",
                ins(np().cat(C::TaperedCup)).unknown(&["wibble"]),
            ),
            (
                "the cup next to the ball behind the mug",
                ins(np().cat(C::TaperedCup))
                    .rel(R::NextTo, np().cat(C::Ball))
                    .unknown(&["behind", "mug"]),
            ),
            (
                "the ball on the left, nearest to me",
                ins(np().cat(C::Ball))
                    .at(Left, 1)
                    .unknown(&["nearest", "to", "me"]),
            ),
            ("the thing next to the object", ins(np())),
            ("", ins(np())),
            ("?!, ...", ins(np())),
            ("give me that please", ins(np())),
        ];
        assert!(cases.len() >= 40);
        let mut failures = Vec::new();
        for (text, want) in &cases {
            let got = Instruction::parse(text);
            if got != *want {
                failures.push(format!("{text:?}\n   got  {got:?}\n   want {want:?}"));
            }
        }
        assert!(
            failures.is_empty(),
            "{} failures:\n{}",
            failures.len(),
            failures.join("\n")
        );
    }

    #[test]
    fn odd_input_never_panics() {
        for text in [
            "l",
            "t",
            "not",
            "but",
            "can",
            "from the",
            "next to",
            "second",
            "the the the",
            "behind behind behind",
            "left of",
            "on the",
            "nearest to",
            "99999999999999999999th",
            "0th",
            "¡Dame la caja roja!",
            "赤い箱",
            "🙂 red 🙂 box",
            "red\tbox\nplease",
            "NOT NOT red",
            "but anything but",
            "the l t shaped",
            "of of of left",
        ] {
            let parsed = Instruction::parse(text);
            assert_eq!(
                parsed,
                Instruction::parse(text),
                "{text:?} is deterministic"
            );
        }
        let long = "the red box next to ".repeat(1000);
        let parsed = Instruction::parse(&long);
        assert_eq!(parsed.target.colour, Some(ColourName::Red));
        assert_eq!(parsed.target.category, Some(Category::Box));
        assert!(parsed.relation.is_some());
    }

    #[test]
    fn emptiness() {
        let gibberish = Instruction::parse("flurble the wibble");
        assert!(gibberish.is_empty());
        assert_eq!(gibberish.unknown, ["flurble", "wibble"]);
        assert!(Instruction::parse("the object please").is_empty());
        assert!(!Instruction::parse("not the red one").is_empty());
        assert!(!Instruction::parse("the leftmost").is_empty());
        assert!(!Instruction::parse("the thing behind the mug").is_empty());
    }

    #[test]
    fn categories_round_trip_and_cover_the_library() {
        // the strings tog-sim's object library uses
        let library = [
            "box",
            "cylinder",
            "ball",
            "capsule",
            "egg",
            "superquadric",
            "rounded box",
            "tapered cup",
            "chamfered box",
            "puck",
            "mug",
            "bowl",
            "bottle",
            "L block",
            "T block",
            "banana",
            "rock",
        ];
        assert_eq!(Category::ALL.map(Category::as_str), library);
        for c in Category::ALL {
            assert_eq!(Category::from_name(c.as_str()), Some(c));
            // each category's own name, as a user would type it, parses to it
            let parsed = Instruction::parse(&format!("the {}", c.as_str()));
            assert_eq!(parsed.target.category, Some(c), "{c}");
            assert!(parsed.unknown.is_empty(), "{c}: {:?}", parsed.unknown);
            let suffix = if c.as_str().ends_with('x') { "es" } else { "s" };
            let plural = Instruction::parse(&format!("one of the {}{suffix}", c.as_str()));
            assert_eq!(plural.target.category, Some(c), "{c}s");
        }
        assert_eq!(Category::from_name("l BLOCK"), Some(Category::LBlock));
        assert_eq!(Category::from_name("table"), None);
    }

    #[test]
    fn shape_classes() {
        use ShapeClass as S;
        for (c, s) in [
            (C::Box, S::Box),
            (C::RoundedBox, S::Box),
            (C::Cylinder, S::Cylinder),
            (C::Bottle, S::Cylinder),
            (C::Ball, S::Sphere),
            (C::Egg, S::Sphere),
            (C::Capsule, S::Elongated),
            (C::Banana, S::Elongated),
            (C::Mug, S::Concave),
            (C::Bowl, S::Concave),
            (C::Rock, S::Irregular),
            (C::LBlock, S::Irregular),
        ] {
            assert_eq!(c.shape_class(), s, "{c}");
        }
    }

    #[test]
    fn tokenising_splits_hyphens_and_marks_clauses() {
        let w = |s: &str| Token::Word(s.to_owned());
        assert_eq!(
            tokenise("Don't pick the L-shaped one, pick the 'red' one!"),
            [
                w("dont"),
                w("pick"),
                w("the"),
                w("l"),
                w("shaped"),
                w("one"),
                Token::Break,
                w("pick"),
                w("the"),
                w("red"),
                w("one"),
                Token::Break,
            ]
        );
        assert!(tokenise(" ,, ").is_empty());
    }
}
