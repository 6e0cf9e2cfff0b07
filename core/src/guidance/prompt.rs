//! TeCH's text guidance (section 3.1, appendix "VQA Questions"): the garments a human parser finds, the questions
//! put to a VQA model about them, and the prompts built from the answers for every view the optimisation renders.
//!
//! Everything here is a pure function of the parser's labels and the VQA answers; the models themselves are
//! behind the `ask` closure (a BLIP bundle in the paper profile, a table in the tests).
//!
//! Sources, and where they differ:
//! * The question table is the paper's Table 5 (`Q_GENERAL`, `Q_GARMENTS`), asked with the paper's wording.
//!   The released code (`utils/get_prompt_blip.py`) words two questions differently ("hair style", "Do this
//!   person has facial hair?") and drops a "?"; we keep the paper's grammatical wording, which is what a model
//!   fine-tuned on VQA 2.0 expects.
//! * The template that joins the answers is the released code's (the paper only says "concatenate all the
//!   answers"): `a [V] <class>, <hair colour> <hairstyle> hair, <face>, [V] <colour> <style> <kind> <garment>, ...,
//!   <beard> beard, <pose>`. The code never asks "What is this person wearing?" (the garment questions cover it);
//!   neither do we, so that question is listed for completeness and marked unused.
//! * De-duplication: the code drops a colour or style answer that is already part of the garment's kind and the
//!   garment word when the kind already names it; the paper says "remove repeated words". We do both, the
//!   latter within each comma-separated phrase, so that the special token before every garment and nouns that
//!   recur across phrases ("hair", "beard") stay where the code puts them.

use std::fmt;

/// The subject token [V] of the DreamBooth model; "sks" is what the released code trains and prompts with.
pub const SUBJECT_TOKEN: &str = "sks";

/// The extra description for normal renders, P_norm (section 3.3). The paper's wording; the released config has
/// "a smooth and detailed sculpture of", joined with a second " of " (it renders "... sculpture of of a sks man").
pub const NORMAL_PREFIX: &str = "a detailed sculpture of";

/// The extra description for the face cameras K_face (the paper's "face of"; the code's "the face of").
pub const FACE_PREFIX: &str = "the face of";

/// The ATR dataset's 18 classes in their label order: what the paper's parser (SegFormer-B5 fine-tuned on ATR)
/// outputs per pixel.
pub const ATR_LABELS: [&str; 18] = [
    "background",
    "hat",
    "hair",
    "sunglasses",
    "upper-clothes",
    "skirt",
    "pants",
    "dress",
    "belt",
    "left-shoe",
    "right-shoe",
    "face",
    "left-leg",
    "right-leg",
    "left-arm",
    "right-arm",
    "bag",
    "scarf",
];

/// The garment set G of the appendix, in the order the garments are asked about (and appear in the prompt).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Garment {
    Hat,
    Sunglasses,
    UpperClothes,
    Skirt,
    Pants,
    Dress,
    Belt,
    Shoes,
    Bag,
    Scarf,
}

impl Garment {
    pub const ALL: [Garment; 10] = [
        Garment::Hat,
        Garment::Sunglasses,
        Garment::UpperClothes,
        Garment::Skirt,
        Garment::Pants,
        Garment::Dress,
        Garment::Belt,
        Garment::Shoes,
        Garment::Bag,
        Garment::Scarf,
    ];

    /// The word g that the garment questions use.
    pub fn word(self) -> &'static str {
        match self {
            Garment::Hat => "hat",
            Garment::Sunglasses => "sunglasses",
            Garment::UpperClothes => "upper-clothes",
            Garment::Skirt => "skirt",
            Garment::Pants => "pants",
            Garment::Dress => "dress",
            Garment::Belt => "belt",
            Garment::Shoes => "shoes",
            Garment::Bag => "bag",
            Garment::Scarf => "scarf",
        }
    }

    /// The parser classes that make up the garment (both shoes are one garment).
    pub fn parser_labels(self) -> &'static [&'static str] {
        match self {
            Garment::Shoes => &["left-shoe", "right-shoe"],
            other => std::slice::from_ref(&ATR_LABELS[other.atr_index()]),
        }
    }

    fn atr_index(self) -> usize {
        match self {
            Garment::Hat => 1,
            Garment::Sunglasses => 3,
            Garment::UpperClothes => 4,
            Garment::Skirt => 5,
            Garment::Pants => 6,
            Garment::Dress => 7,
            Garment::Belt => 8,
            Garment::Shoes => 9,
            Garment::Bag => 16,
            Garment::Scarf => 17,
        }
    }
}

impl fmt::Display for Garment {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.word())
    }
}

/// The garments present in a parse: `labels` holds one class index per pixel into `label_names` (the parser's
/// classes, matched to the ATR names without regard to case), `person` optionally restricts the count to the
/// person mask (the code multiplies by the image's alpha). A garment is present when at least `min_pixels`
/// pixels carry one of its classes; the released code uses 1.
pub fn garments_in(labels: &[u16], person: Option<&[bool]>, label_names: &[String], min_pixels: usize) -> Vec<Garment> {
    let mut counts = vec![0usize; label_names.len()];
    for (i, &l) in labels.iter().enumerate() {
        if person.is_none_or(|m| m.get(i).copied().unwrap_or(false))
            && let Some(c) = counts.get_mut(l as usize)
        {
            *c += 1;
        }
    }
    Garment::ALL
        .into_iter()
        .filter(|g| {
            let n: usize = label_names
                .iter()
                .zip(&counts)
                .filter(|(name, _)| g.parser_labels().iter().any(|l| l.eq_ignore_ascii_case(name.trim())))
                .map(|(_, &c)| c)
                .sum();
            n >= min_pixels.max(1)
        })
        .collect()
}

/// The class index of every pixel: the arg-max of `logits` laid out as the parser outputs them, [classes, h, w]
/// (the batch of one dropped). Ties go to the lower class, as `argmax` does.
pub fn argmax_labels(logits: &[f32], classes: usize, height: usize, width: usize) -> Vec<u16> {
    let plane = height * width;
    assert_eq!(logits.len(), classes * plane, "logits are [classes, height, width]");
    (0..plane)
        .map(|p| {
            let mut best = 0usize;
            for c in 1..classes {
                if logits[c * plane + p] > logits[best * plane + p] {
                    best = c;
                }
            }
            best as u16
        })
        .collect()
}

/// What a question in the table is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Use {
    /// Asked; its answer goes into the prompt (or decides what is asked next).
    Asked,
    /// In the paper's table, not asked by the released code, not asked here.
    Unused,
}

/// Q_general of the appendix's table, in its order.
pub const Q_GENERAL: [(&str, Use); 8] = [
    (Q_GENDER, Use::Asked),
    ("What is this person wearing?", Use::Unused),
    (Q_HAIR_COLOR, Use::Asked),
    (Q_HAIRSTYLE, Use::Asked),
    (Q_FACE, Use::Asked),
    (Q_HAS_FACIAL_HAIR, Use::Asked),
    (Q_FACIAL_HAIR, Use::Asked),
    (Q_POSE, Use::Asked),
];

/// Q_garments of the table, with `{g}` the garment word and `{d}` the kind from the second answer (`{d} {g}` is
/// the kind followed by the garment word where the kind does not already name it).
pub const Q_GARMENTS: [&str; 4] = [
    "Is this person wearing {g}?",
    "What {g} is the person wearing?",
    "What is the color of the {d} {g}?",
    "What is the style of the {d} {g}?",
];

pub const Q_GENDER: &str = "Is this person a man or a woman?";
pub const Q_HAIR_COLOR: &str = "What is the hair color of this person?";
pub const Q_HAIRSTYLE: &str = "What is the hairstyle of this person?";
pub const Q_FACE: &str = "Describe the facial appearance of this person.";
pub const Q_HAS_FACIAL_HAIR: &str = "Does this person have facial hair?";
pub const Q_FACIAL_HAIR: &str = "How is the facial hair of this person?";
pub const Q_POSE: &str = "Describe the pose of this person.";

/// A garment question with its words filled in; runs of spaces are closed up (an empty `{g}` would leave
/// "the t-shirt ?"; BLIP's BERT tokenizer splits on whitespace and punctuation, so the model sees the same tokens).
pub fn garment_question(template: &str, g: &str, d: &str) -> String {
    squash(&template.replace("{g}", g).replace("{d}", d)).replace(" ?", "?")
}

/// The subject class noun, from the gender answer: "woman" is tested first, since "woman" contains "man".
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Subject {
    Man,
    Woman,
    Person,
}

impl Subject {
    pub fn from_answer(answer: &str) -> Subject {
        let a = normalise(answer);
        if a.contains("woman") {
            Subject::Woman
        } else if a.contains("man") {
            Subject::Man
        } else {
            Subject::Person
        }
    }

    /// The class word of DreamBooth's class prompt ("a man", "a woman").
    pub fn noun(self) -> &'static str {
        match self {
            Subject::Man => "man",
            Subject::Woman => "woman",
            Subject::Person => "person",
        }
    }
}

/// Whether the garment is asked about without the "Is this person wearing g?" check. The released code means:
/// without a dress, the upper clothes always, and pants (skirt) unless a skirt (pants) was parsed too. Its test
/// reads `'skirt' not in g` (the label string itself, always true), which keeps both whenever there is no dress;
/// we test the parsed set as intended, so a parse with both asks the VQA model which it is.
pub fn skips_check(g: Garment, parsed: &[Garment]) -> bool {
    if parsed.contains(&Garment::Dress) {
        return false;
    }
    match g {
        Garment::UpperClothes => true,
        Garment::Pants => !parsed.contains(&Garment::Skirt),
        Garment::Skirt => !parsed.contains(&Garment::Pants),
        _ => false,
    }
}

/// A BLIP answer as the prompt uses it: the "Answer: " prefix some hosts add removed, lower case (BLIP answers in
/// lower case; a model that does not is brought in line), single spaces.
pub fn normalise(answer: &str) -> String {
    let a = answer.trim();
    let a = a.strip_prefix("Answer:").or_else(|| a.strip_prefix("answer:")).unwrap_or(a);
    squash(&a.to_lowercase())
}

fn squash(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// One phrase of the prompt with repeated words removed (first occurrence kept) and runs of spaces closed.
pub fn dedup_words(phrase: &str) -> String {
    let mut seen: Vec<&str> = Vec::new();
    for w in phrase.split_whitespace() {
        if !seen.contains(&w) {
            seen.push(w);
        }
    }
    seen.join(" ")
}

/// The description of one person: the prompt P (with the subject token) and its parts.
#[derive(Clone, Debug, PartialEq)]
pub struct Description {
    pub subject: Subject,
    /// The garments the parser found that the VQA model confirmed, in the prompt's order.
    pub garments: Vec<Garment>,
    /// P = [V] + P_VQA: the comma-joined phrases.
    pub prompt: String,
    /// Every question asked and its normalised answer, in order (for the report).
    pub asked: Vec<(String, String)>,
}

/// Builds P from the parsed garments and a VQA model (`ask`: question -> answer). The question order is the
/// released code's: gender, hair colour, hairstyle, face, then each parsed garment in [`Garment::ALL`] order,
/// then facial hair, then pose.
pub fn describe<E>(
    parsed: &[Garment],
    token: &str,
    ask: &mut dyn FnMut(&str) -> Result<String, E>,
) -> Result<Description, E> {
    let mut asked = Vec::new();
    let mut q = |question: &str| -> Result<String, E> {
        let a = normalise(&ask(question)?);
        asked.push((question.to_string(), a.clone()));
        Ok(a)
    };
    let subject = Subject::from_answer(&q(Q_GENDER)?);
    let mut phrases = vec![format!("a {token} {}", subject.noun())];
    let hair_color = q(Q_HAIR_COLOR)?;
    let hairstyle = q(Q_HAIRSTYLE)?;
    phrases.push(format!("{hair_color} {hairstyle} hair"));
    phrases.push(q(Q_FACE)?);

    let mut garments = Vec::new();
    for g in Garment::ALL.into_iter().filter(|g| parsed.contains(g)) {
        let word = g.word();
        if !skips_check(g, parsed) && !q(&garment_question(Q_GARMENTS[0], word, ""))?.contains("yes") {
            continue;
        }
        let kind = q(&garment_question(Q_GARMENTS[1], word, ""))?;
        // "upper-clothes" is a parser class, not a word anyone wears: the kind ("t-shirt") stands alone.
        let noun = if kind.contains(word) || g == Garment::UpperClothes { "" } else { word };
        let color = q(&garment_question(Q_GARMENTS[2], noun, &kind))?;
        let style = q(&garment_question(Q_GARMENTS[3], noun, &kind))?;
        // The code's containment test: an answer that is already part of the kind or the garment word adds
        // nothing ("jeans" for the style of "jeans").
        let keep = |a: String| if kind.contains(a.as_str()) || noun.contains(a.as_str()) { String::new() } else { a };
        let (color, style) = (keep(color), keep(style));
        phrases.push(format!("{token} {color} {style} {kind} {noun}"));
        garments.push(g);
    }

    if q(Q_HAS_FACIAL_HAIR)?.contains("yes") {
        let beard = q(Q_FACIAL_HAIR)?;
        if beard != "none" {
            phrases.push(format!("{beard} beard"));
        }
    }
    phrases.push(q(Q_POSE)?);

    let prompt = join_phrases(&phrases);
    Ok(Description { subject, garments, prompt, asked })
}

/// Phrases joined with ", ", each de-duplicated, empty ones left out (an empty answer leaves no ", ,").
pub fn join_phrases(phrases: &[String]) -> String {
    phrases.iter().map(|p| dedup_words(p)).filter(|p| !p.is_empty()).collect::<Vec<_>>().join(", ")
}

/// The view word class of a camera (the paper's "front/side/back/overhead view"). The boundaries are the
/// released code's (`get_view_direction` with `angle_front` 60°, `angle_overhead` 30°, `phi_diff` 30°): front
/// within 30° of the person's front, back within 30° of their back, side between; overhead when the camera is
/// within 30° of straight above (the code also has "bottom", within 30° of straight below).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ViewDirection {
    Front,
    Side,
    Back,
    Overhead,
    Bottom,
}

impl ViewDirection {
    /// From the camera's azimuth about the person (0° = in front, any sign or turn) and its elevation above the
    /// horizontal (the paper's cameras all have 0°).
    pub fn of(azimuth_deg: f32, elevation_deg: f32) -> ViewDirection {
        if elevation_deg >= 60.0 {
            return ViewDirection::Overhead;
        }
        if elevation_deg <= -60.0 {
            return ViewDirection::Bottom;
        }
        let a = (azimuth_deg + 30.0).rem_euclid(360.0);
        if a < 60.0 {
            ViewDirection::Front
        } else if (180.0..240.0).contains(&a) {
            ViewDirection::Back
        } else {
            ViewDirection::Side
        }
    }

    /// The words added to the prompt.
    pub fn words(self) -> &'static str {
        match self {
            ViewDirection::Front => "front view",
            ViewDirection::Side => "side view",
            ViewDirection::Back => "back view",
            ViewDirection::Overhead => "overhead view",
            ViewDirection::Bottom => "bottom view",
        }
    }
}

/// What is rendered for the guidance: normals (geometry stage, P_norm) or albedo (texture stage, P).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Render {
    Normals,
    Colour,
}

/// The prompt for one sampled view, as the code composes it: `[prefix] P, <d> view`, where the prefix is
/// "a detailed sculpture of" for normal renders and "the face of" for face cameras (both for a face normal
/// render). The code appends ", {text_extra}" even when the extra text is empty, which leaves a trailing ", ";
/// we leave the comma out when there is no extra text.
pub fn view_prompt(p: &str, view: ViewDirection, face: bool, render: Render, extra: &str) -> String {
    let mut s = String::new();
    if render == Render::Normals {
        s.push_str(NORMAL_PREFIX);
        s.push(' ');
    }
    if face {
        s.push_str(FACE_PREFIX);
        s.push(' ');
    }
    s.push_str(p);
    s.push_str(", ");
    s.push_str(view.words());
    if !extra.trim().is_empty() {
        s.push_str(", ");
        s.push_str(extra.trim());
    }
    s
}

/// The negative prompt of classifier-free guidance: the code's default, empty.
pub const NEGATIVE_PROMPT: &str = "";

/// The class prompt of DreamBooth's prior preservation (appendix, "Preliminaries"): "a man" / "a woman".
pub fn class_prompt(subject: Subject) -> String {
    format!("a {}", subject.noun())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    /// A VQA "model" answering from a table; an unknown question is a test failure naming it.
    fn table<'a>(answers: &'a [(&'a str, &'a str)]) -> impl FnMut(&str) -> Result<String, String> + 'a {
        let map: HashMap<&str, &str> = answers.iter().copied().collect();
        move |q: &str| map.get(q).map(|a| a.to_string()).ok_or_else(|| format!("unexpected question {q:?}"))
    }

    const BASE: [(&str, &str); 7] = [
        (Q_GENDER, "man"),
        (Q_HAIR_COLOR, "black"),
        (Q_HAIRSTYLE, "short"),
        (Q_FACE, "smiling"),
        (Q_HAS_FACIAL_HAIR, "no"),
        (Q_FACIAL_HAIR, "none"),
        (Q_POSE, "standing"),
    ];

    fn with<'a>(extra: &[(&'a str, &'a str)]) -> Vec<(&'a str, &'a str)> {
        let mut v: Vec<(&str, &str)> = BASE.to_vec();
        v.extend_from_slice(extra);
        v
    }

    fn build(parsed: &[Garment], answers: &[(&str, &str)]) -> Description {
        describe(parsed, SUBJECT_TOKEN, &mut table(answers)).unwrap()
    }

    #[test]
    fn the_tables_are_the_papers() {
        assert_eq!(Q_GENERAL.len(), 8, "eight general questions");
        assert_eq!(Q_GENERAL.iter().filter(|(_, u)| *u == Use::Unused).count(), 1);
        assert_eq!(Q_GARMENTS.len(), 4, "four garment questions");
        let words: Vec<&str> = Garment::ALL.iter().map(|g| g.word()).collect();
        assert_eq!(
            words,
            ["hat", "sunglasses", "upper-clothes", "skirt", "pants", "dress", "belt", "shoes", "bag", "scarf"],
            "the appendix's G, in the code's order"
        );
        for g in Garment::ALL {
            for l in g.parser_labels() {
                assert!(ATR_LABELS.contains(l), "{g}: {l} is an ATR class");
            }
        }
    }

    #[test]
    fn garments_come_from_parser_pixels_inside_the_person() {
        let names: Vec<String> = ATR_LABELS.iter().map(|s| s.to_string()).collect();
        // (labels, mask, min_pixels, expected)
        let shoes = ATR_LABELS.iter().position(|l| *l == "right-shoe").unwrap() as u16;
        let cases: &[(&[u16], Option<&[bool]>, usize, &[Garment])] = &[
            (&[0, 0, 2, 11], None, 1, &[]),
            (&[4, 6, 0, 0], None, 1, &[Garment::UpperClothes, Garment::Pants]),
            (&[shoes, 1, 0, 0], None, 1, &[Garment::Hat, Garment::Shoes]),
            (&[4, 6, 0, 0], Some(&[true, false, true, true]), 1, &[Garment::UpperClothes]),
            (&[4, 4, 6, 0], None, 2, &[Garment::UpperClothes]),
            (&[17, 16, 8, 7], None, 1, &[Garment::Dress, Garment::Belt, Garment::Bag, Garment::Scarf]),
        ];
        for (labels, mask, min, want) in cases {
            assert_eq!(garments_in(labels, *mask, &names, *min), *want, "labels {labels:?} mask {mask:?}");
        }
        // Names are matched without regard to case (Hugging Face configs write "Upper-clothes").
        let capital: Vec<String> = names.iter().map(|n| n[..1].to_uppercase() + &n[1..]).collect();
        assert_eq!(garments_in(&[4], None, &capital, 1), [Garment::UpperClothes]);
    }

    #[test]
    fn argmax_reads_class_major_logits() {
        // 2 classes x 1 x 3 pixels.
        let logits = [0.0, 5.0, 1.0, 1.0, 2.0, 1.0];
        assert_eq!(argmax_labels(&logits, 2, 1, 3), [1, 0, 0]);
    }

    #[test]
    fn the_class_noun_follows_the_gender_answer() {
        for (answer, subject) in [
            ("man", Subject::Man),
            ("woman", Subject::Woman),
            ("a woman", Subject::Woman),
            ("Man", Subject::Man),
            ("child", Subject::Person),
            ("", Subject::Person),
        ] {
            assert_eq!(Subject::from_answer(answer), subject, "{answer:?}");
        }
        assert_eq!(class_prompt(Subject::Woman), "a woman");
    }

    #[test]
    fn answers_are_normalised() {
        for (raw, clean) in [("Answer: Blue", "blue"), ("  light   brown ", "light brown"), ("answer: yes", "yes")] {
            assert_eq!(normalise(raw), clean);
        }
    }

    #[test]
    fn which_garments_skip_the_is_wearing_check() {
        use Garment::*;
        // (garment, parsed set, skips the check)
        let cases: &[(Garment, &[Garment], bool)] = &[
            (UpperClothes, &[UpperClothes, Pants], true),
            (Pants, &[UpperClothes, Pants], true),
            (Skirt, &[UpperClothes, Skirt], true),
            (Pants, &[Pants, Skirt], false),
            (Skirt, &[Pants, Skirt], false),
            (UpperClothes, &[UpperClothes, Dress], false),
            (Dress, &[Dress], false),
            (Hat, &[Hat, UpperClothes], false),
            (Shoes, &[Shoes], false),
        ];
        for (g, parsed, skips) in cases {
            assert_eq!(skips_check(*g, parsed), *skips, "{g} in {parsed:?}");
        }
    }

    #[test]
    fn a_garment_the_vqa_model_denies_is_left_out() {
        let d = build(
            &[Garment::Hat, Garment::UpperClothes],
            &with(&[
                ("Is this person wearing hat?", "no"),
                ("What upper-clothes is the person wearing?", "t-shirt"),
                ("What is the color of the t-shirt?", "white"),
                ("What is the style of the t-shirt?", "casual"),
            ]),
        );
        assert_eq!(d.garments, [Garment::UpperClothes]);
        assert!(!d.prompt.contains("hat"), "{}", d.prompt);
        assert!(d.asked.iter().all(|(q, _)| q != "What hat is the person wearing?"));
    }

    #[test]
    fn the_garment_word_is_dropped_when_the_kind_names_it() {
        // (garment, kind answer, the garment's phrase)
        let cases = [
            (Garment::Pants, "jeans", "sks blue slim jeans pants"),
            (Garment::Pants, "cargo pants", "sks blue slim cargo pants"),
            (Garment::UpperClothes, "hoodie", "sks blue slim hoodie"),
            (Garment::Shoes, "sneakers", "sks blue slim sneakers shoes"),
        ];
        for (g, kind, phrase) in cases {
            let noun = if kind.contains(g.word()) || g == Garment::UpperClothes { "" } else { g.word() };
            let owned = [
                (garment_question(Q_GARMENTS[0], g.word(), ""), "yes".to_string()),
                (garment_question(Q_GARMENTS[1], g.word(), ""), kind.to_string()),
                (garment_question(Q_GARMENTS[2], noun, kind), "blue".to_string()),
                (garment_question(Q_GARMENTS[3], noun, kind), "slim".to_string()),
            ];
            let extra: Vec<(&str, &str)> = owned.iter().map(|(q, a)| (q.as_str(), a.as_str())).collect();
            let d = build(&[g], &with(&extra));
            assert_eq!(d.prompt.split(", ").nth(3), Some(phrase), "{g} as {kind:?}: {}", d.prompt);
        }
    }

    #[test]
    fn colour_and_style_already_in_the_kind_are_dropped() {
        // (colour, style, kind, phrase)
        let cases = [
            ("blue", "denim", "jeans", "sks blue denim jeans"),
            ("denim", "jeans", "denim jeans", "sks denim jeans"),
            ("black", "leather", "black leather jacket", "sks black leather jacket"),
            ("red", "red", "sweater", "sks red sweater"),
        ];
        for (color, style, kind, phrase) in cases {
            let owned = [
                ("What upper-clothes is the person wearing?".to_string(), kind.to_string()),
                (garment_question(Q_GARMENTS[2], "", kind), color.to_string()),
                (garment_question(Q_GARMENTS[3], "", kind), style.to_string()),
            ];
            let extra: Vec<(&str, &str)> = owned.iter().map(|(q, a)| (q.as_str(), a.as_str())).collect();
            let d = build(&[Garment::UpperClothes], &with(&extra));
            assert_eq!(d.prompt.split(", ").nth(3), Some(phrase), "{color}/{style}/{kind}: {}", d.prompt);
        }
    }

    #[test]
    fn repeated_words_are_removed_within_a_phrase_only() {
        let cases = [
            ("black long hair hair", "black long hair"),
            ("sks  blue blue jeans", "sks blue jeans"),
            ("", ""),
            ("a b a b c", "a b c"),
        ];
        for (raw, clean) in cases {
            assert_eq!(dedup_words(raw), clean);
        }
        let joined = join_phrases(&["a sks man".into(), String::new(), "sks red hat".into(), "hair hair".into()]);
        assert_eq!(joined, "a sks man, sks red hat, hair", "the token recurs across phrases, empty ones vanish");
    }

    #[test]
    fn a_beard_is_described_only_when_confirmed_and_not_none() {
        // (has facial hair, how, the beard phrase if any)
        let cases = [("yes", "short", Some("short beard")), ("yes", "none", None), ("no", "long", None)];
        for (has, how, phrase) in cases {
            let mut answers = with(&[]);
            answers.retain(|(q, _)| *q != Q_HAS_FACIAL_HAIR && *q != Q_FACIAL_HAIR);
            answers.extend([(Q_HAS_FACIAL_HAIR, has), (Q_FACIAL_HAIR, how)]);
            let d = build(&[], &answers);
            assert_eq!(d.prompt.split(", ").find(|p| p.ends_with("beard")), phrase, "{has}/{how}: {}", d.prompt);
            let asked_how = d.asked.iter().any(|(q, _)| q == Q_FACIAL_HAIR);
            assert_eq!(asked_how, has == "yes");
        }
    }

    #[test]
    fn the_questions_are_asked_in_the_codes_order() {
        let d = build(
            &[Garment::Shoes, Garment::UpperClothes],
            &with(&[
                ("What upper-clothes is the person wearing?", "shirt"),
                ("What is the color of the shirt?", "white"),
                ("What is the style of the shirt?", "button down"),
                ("Is this person wearing shoes?", "yes"),
                ("What shoes is the person wearing?", "boots"),
                ("What is the color of the boots shoes?", "brown"),
                ("What is the style of the boots shoes?", "leather"),
            ]),
        );
        let order: Vec<&str> = d.asked.iter().map(|(q, _)| q.as_str()).collect();
        assert_eq!(
            order,
            [
                Q_GENDER,
                Q_HAIR_COLOR,
                Q_HAIRSTYLE,
                Q_FACE,
                "What upper-clothes is the person wearing?",
                "What is the color of the shirt?",
                "What is the style of the shirt?",
                "Is this person wearing shoes?",
                "What shoes is the person wearing?",
                "What is the color of the boots shoes?",
                "What is the style of the boots shoes?",
                Q_HAS_FACIAL_HAIR,
                Q_POSE,
            ]
        );
    }

    /// The worked example of section 3.1 and Fig. 2: a woman in a hat, a top, a skirt, a belt and shoes (the
    /// garments the paper names), described in the released code's template. (The paper's own example prompts
    /// are printed inside its figures, which the source text does not carry; this is the same template filled
    /// with the answers BLIP gives in 1-3 words.)
    #[test]
    fn the_papers_example_prompt_is_reproduced() {
        let parsed = [Garment::Hat, Garment::UpperClothes, Garment::Skirt, Garment::Belt, Garment::Shoes];
        let answers = [
            (Q_GENDER, "woman"),
            (Q_HAIR_COLOR, "brown"),
            (Q_HAIRSTYLE, "long"),
            (Q_FACE, "smiling"),
            ("Is this person wearing hat?", "yes"),
            ("What hat is the person wearing?", "straw hat"),
            ("What is the color of the straw hat?", "beige"),
            ("What is the style of the straw hat?", "straw"),
            ("What upper-clothes is the person wearing?", "blouse"),
            ("What is the color of the blouse?", "white"),
            ("What is the style of the blouse?", "short sleeve"),
            ("What skirt is the person wearing?", "skirt"),
            ("What is the color of the skirt?", "red"),
            ("What is the style of the skirt?", "pleated"),
            ("Is this person wearing belt?", "yes"),
            ("What belt is the person wearing?", "leather"),
            ("What is the color of the leather belt?", "black"),
            ("What is the style of the leather belt?", "leather"),
            ("Is this person wearing shoes?", "yes"),
            ("What shoes is the person wearing?", "sandals"),
            ("What is the color of the sandals shoes?", "brown"),
            ("What is the style of the sandals shoes?", "flat"),
            (Q_HAS_FACIAL_HAIR, "no"),
            (Q_POSE, "standing"),
        ];
        let d = build(&parsed, &answers);
        assert_eq!(d.subject, Subject::Woman);
        let p = "a sks woman, brown long hair, smiling, sks beige straw hat, sks white short sleeve blouse, \
                 sks red pleated skirt, sks black leather belt, sks brown flat sandals shoes, standing";
        assert_eq!(d.prompt, p);
        // The prompts the guidance is given, per render and camera.
        let cases = [
            (ViewDirection::Front, false, Render::Colour, format!("{p}, front view")),
            (ViewDirection::Back, false, Render::Normals, format!("a detailed sculpture of {p}, back view")),
            (ViewDirection::Side, true, Render::Colour, format!("the face of {p}, side view")),
            (
                ViewDirection::Front,
                true,
                Render::Normals,
                format!("a detailed sculpture of the face of {p}, front view"),
            ),
        ];
        for (view, face, render, want) in cases {
            assert_eq!(view_prompt(&d.prompt, view, face, render, ""), want);
        }
        assert_eq!(
            view_prompt("a sks man", ViewDirection::Side, false, Render::Colour, "hairnet"),
            "a sks man, side view, hairnet"
        );
    }

    #[test]
    fn view_words_follow_the_codes_boundaries() {
        // (azimuth, elevation, direction)
        let cases = [
            (0.0, 0.0, ViewDirection::Front),
            (29.9, 0.0, ViewDirection::Front),
            (-30.0, 0.0, ViewDirection::Front),
            (30.0, 0.0, ViewDirection::Side),
            (-30.1, 0.0, ViewDirection::Side),
            (90.0, 0.0, ViewDirection::Side),
            (149.9, 0.0, ViewDirection::Side),
            (150.0, 0.0, ViewDirection::Back),
            (180.0, 0.0, ViewDirection::Back),
            (-180.0, 0.0, ViewDirection::Back),
            (-150.1, 0.0, ViewDirection::Back),
            (-149.9, 0.0, ViewDirection::Side),
            (390.0, 0.0, ViewDirection::Side),
            (0.0, 60.0, ViewDirection::Overhead),
            (180.0, 75.0, ViewDirection::Overhead),
            (0.0, 59.0, ViewDirection::Front),
            (0.0, -60.0, ViewDirection::Bottom),
        ];
        for (az, el, want) in cases {
            assert_eq!(ViewDirection::of(az, el), want, "azimuth {az}, elevation {el}");
        }
    }
}
