//! Every word the guest or the operator reads, in one table: one row per [`Text`], one column per [`Lang`]. The
//! match below is exhaustive, so a new text cannot ship without all of its translations. `{}` in a text is filled
//! by [`fill`]; each translation has the same number of them (checked by a test).

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Lang {
    En,
    De,
}

impl Lang {
    pub const ALL: [Lang; 2] = [Lang::En, Lang::De];

    pub fn parse(s: &str) -> Option<Lang> {
        match s {
            "en" => Some(Lang::En),
            "de" => Some(Lang::De),
            _ => None,
        }
    }

    /// The other language (the guest's language button switches between the two shipped).
    pub fn next(self) -> Lang {
        match self {
            Lang::En => Lang::De,
            Lang::De => Lang::En,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Text {
    LanguageButton,
    OneMoment,
    OneMomentDetail,
    AttractTitle,
    AttractSubtitle,
    AttractTap,
    ConsentTitle,
    ConsentPhoto,
    ConsentUse,
    ConsentNothingLeaves,
    ConsentDeleted,
    ConsentAccept,
    ConsentDecline,
    LiveTitle,
    LiveLooking,
    LiveStepIn,
    LiveFeet,
    LiveArms,
    LiveTooClose,
    LiveTooFar,
    LiveReady,
    LiveTakePhoto,
    LiveCancel,
    CheckPerson,
    CheckFeet,
    CheckArms,
    CheckDistance,
    CountdownHold,
    CaptureSmile,
    ProcessingTitle,
    ProcessingStageStarting,
    ProcessingStageFit,
    ProcessingStageClothed,
    ProcessingStageColours,
    ProcessingStageEncode,
    ProcessingEta,
    ProcessingAlmost,
    ProcessingTip1,
    ProcessingTip2,
    ProcessingTip3,
    PreviewTitle,
    PreviewDrag,
    ClipIdle,
    ClipWave,
    ClipWalk,
    ViewFront,
    ViewBack,
    PreviewSave,
    PreviewRetake,
    PreviewDelete,
    PreviewLoading,
    ExportTitle,
    ExportWriting,
    ExportDontPull,
    DoneTitle,
    DoneFile,
    DoneTakeStick,
    DoneWaitStick,
    DoneFinish,
    ErrorCameraTitle,
    ErrorCameraWay,
    ErrorNoStickTitle,
    ErrorNoStickWay,
    ErrorStickFullTitle,
    ErrorStickFullWay,
    ErrorStickPulledTitle,
    ErrorStickPulledWay,
    ErrorReconTitle,
    ErrorReconWay,
    TryAgain,
    ErrorRetake,
    ErrorGiveUp,
    DeleteConfirmTitle,
    DeleteConfirmBody,
    DeleteConfirmYes,
    DeleteConfirmNo,
    IdleTitle,
    IdleBody,
    IdleContinue,
    OperatorTitle,
    OperatorPin,
    OperatorWrongPin,
    OperatorCounters,
    OperatorHealth,
    OperatorWipe,
    OperatorClose,
    OperatorErrors,
    OperatorNoErrors,
    OperatorStop,
    OperatorPowerOff,
    OperatorConfirm,
    OperatorClear,
}

impl Text {
    /// Every text, for the tests (keep in the enum's order).
    pub const ALL: &'static [Text] = &[
        Text::LanguageButton,
        Text::OneMoment,
        Text::OneMomentDetail,
        Text::AttractTitle,
        Text::AttractSubtitle,
        Text::AttractTap,
        Text::ConsentTitle,
        Text::ConsentPhoto,
        Text::ConsentUse,
        Text::ConsentNothingLeaves,
        Text::ConsentDeleted,
        Text::ConsentAccept,
        Text::ConsentDecline,
        Text::LiveTitle,
        Text::LiveLooking,
        Text::LiveStepIn,
        Text::LiveFeet,
        Text::LiveArms,
        Text::LiveTooClose,
        Text::LiveTooFar,
        Text::LiveReady,
        Text::LiveTakePhoto,
        Text::LiveCancel,
        Text::CheckPerson,
        Text::CheckFeet,
        Text::CheckArms,
        Text::CheckDistance,
        Text::CountdownHold,
        Text::CaptureSmile,
        Text::ProcessingTitle,
        Text::ProcessingStageStarting,
        Text::ProcessingStageFit,
        Text::ProcessingStageClothed,
        Text::ProcessingStageColours,
        Text::ProcessingStageEncode,
        Text::ProcessingEta,
        Text::ProcessingAlmost,
        Text::ProcessingTip1,
        Text::ProcessingTip2,
        Text::ProcessingTip3,
        Text::PreviewTitle,
        Text::PreviewDrag,
        Text::ClipIdle,
        Text::ClipWave,
        Text::ClipWalk,
        Text::ViewFront,
        Text::ViewBack,
        Text::PreviewSave,
        Text::PreviewRetake,
        Text::PreviewDelete,
        Text::PreviewLoading,
        Text::ExportTitle,
        Text::ExportWriting,
        Text::ExportDontPull,
        Text::DoneTitle,
        Text::DoneFile,
        Text::DoneTakeStick,
        Text::DoneWaitStick,
        Text::DoneFinish,
        Text::ErrorCameraTitle,
        Text::ErrorCameraWay,
        Text::ErrorNoStickTitle,
        Text::ErrorNoStickWay,
        Text::ErrorStickFullTitle,
        Text::ErrorStickFullWay,
        Text::ErrorStickPulledTitle,
        Text::ErrorStickPulledWay,
        Text::ErrorReconTitle,
        Text::ErrorReconWay,
        Text::TryAgain,
        Text::ErrorRetake,
        Text::ErrorGiveUp,
        Text::DeleteConfirmTitle,
        Text::DeleteConfirmBody,
        Text::DeleteConfirmYes,
        Text::DeleteConfirmNo,
        Text::IdleTitle,
        Text::IdleBody,
        Text::IdleContinue,
        Text::OperatorTitle,
        Text::OperatorPin,
        Text::OperatorWrongPin,
        Text::OperatorCounters,
        Text::OperatorHealth,
        Text::OperatorWipe,
        Text::OperatorClose,
        Text::OperatorErrors,
        Text::OperatorNoErrors,
        Text::OperatorStop,
        Text::OperatorPowerOff,
        Text::OperatorConfirm,
        Text::OperatorClear,
    ];
}

/// The table: [English, German].
fn row(t: Text) -> [&'static str; 2] {
    use Text::*;
    match t {
        LanguageButton => ["Deutsch", "English"],
        OneMoment => ["One moment…", "Einen Moment …"],
        OneMomentDetail => ["The booth is getting ready.", "Die Fotobox macht sich bereit."],
        AttractTitle => ["Become a 3D avatar", "Werde zum 3D-Avatar"],
        AttractSubtitle => [
            "One photo, about a minute, and you take your moving 3D self home on a USB stick.",
            "Ein Foto, etwa eine Minute, und du nimmst dein bewegtes 3D-Ich auf einem USB-Stick mit nach Hause.",
        ],
        AttractTap => ["Tap anywhere to start", "Zum Starten irgendwo tippen"],
        ConsentTitle => ["Before we start", "Bevor es losgeht"],
        ConsentPhoto => ["We take one photo of you.", "Wir machen ein Foto von dir."],
        ConsentUse => [
            "It is used only to make your avatar, here inside this booth.",
            "Es wird nur für deinen Avatar verwendet, hier in dieser Box.",
        ],
        ConsentNothingLeaves => [
            "Nothing is sent anywhere. The only thing that leaves the booth is your avatar, on your own USB stick.",
            "Nichts wird verschickt. Nur dein Avatar verlässt die Box, auf deinem eigenen USB-Stick.",
        ],
        ConsentDeleted => [
            "Your photo is deleted as soon as you finish, or after 2 minutes if you walk away.",
            "Dein Foto wird gelöscht, sobald du fertig bist, oder nach 2 Minuten, wenn du weggehst.",
        ],
        ConsentAccept => ["I agree — let's go", "Einverstanden — los geht's"],
        ConsentDecline => ["No, thanks", "Nein, danke"],
        LiveTitle => ["Stand like the outline", "Stell dich wie die Figur"],
        LiveLooking => ["Looking for you…", "Wir suchen dich …"],
        LiveStepIn => ["Step into the picture", "Stell dich ins Bild"],
        LiveFeet => ["Step back until your feet are on the line", "Geh zurück, bis deine Füße auf der Linie sind"],
        LiveArms => ["Hold your arms a little away from your body", "Halte die Arme etwas vom Körper weg"],
        LiveTooClose => ["Step back a little", "Geh ein kleines Stück zurück"],
        LiveTooFar => ["Come a little closer", "Komm ein wenig näher"],
        LiveReady => ["Perfect — hold still", "Perfekt — bitte stillhalten"],
        LiveTakePhoto => ["Take my photo", "Foto machen"],
        LiveCancel => ["Cancel", "Abbrechen"],
        CheckPerson => ["You are in the picture", "Du bist im Bild"],
        CheckFeet => ["Feet on the line", "Füße auf der Linie"],
        CheckArms => ["Arms a little out", "Arme etwas abgespreizt"],
        CheckDistance => ["The right distance", "Der richtige Abstand"],
        CountdownHold => ["Hold still", "Stillhalten"],
        CaptureSmile => ["Click!", "Klick!"],
        ProcessingTitle => ["Making your avatar", "Dein Avatar entsteht"],
        ProcessingStageStarting => ["Getting started", "Es geht los"],
        ProcessingStageFit => ["Finding your shape", "Deine Form wird erkannt"],
        ProcessingStageClothed => ["Shaping your clothes", "Deine Kleidung wird geformt"],
        ProcessingStageColours => ["Painting your colours, back included", "Deine Farben werden gemalt, auch hinten"],
        ProcessingStageEncode => ["Packing your file", "Deine Datei wird gepackt"],
        ProcessingEta => ["About {} seconds left", "Noch etwa {} Sekunden"],
        ProcessingAlmost => ["Almost there", "Gleich geschafft"],
        ProcessingTip1 => [
            "Your avatar can wave and walk: try it on the next screen.",
            "Dein Avatar kann winken und gehen: probier es gleich aus.",
        ],
        ProcessingTip2 => [
            "The file works in Blender, game engines and most 3D viewers.",
            "Die Datei funktioniert in Blender, Spiele-Engines und den meisten 3D-Programmen.",
        ],
        ProcessingTip3 => [
            "Your back was guessed from your front: it may look a little plain.",
            "Deine Rückseite wird aus der Vorderseite erraten: sie sieht vielleicht etwas schlicht aus.",
        ],
        PreviewTitle => ["Here you are!", "Da bist du!"],
        PreviewDrag => ["Drag to turn", "Zum Drehen ziehen"],
        ClipIdle => ["Stand", "Stehen"],
        ClipWave => ["Wave", "Winken"],
        ClipWalk => ["Walk", "Gehen"],
        ViewFront => ["Front", "Vorne"],
        ViewBack => ["Back", "Hinten"],
        PreviewSave => ["Save to my USB stick", "Auf meinen USB-Stick"],
        PreviewRetake => ["Take a new photo", "Neues Foto"],
        PreviewDelete => ["Delete", "Löschen"],
        PreviewLoading => ["Loading your avatar…", "Dein Avatar wird geladen …"],
        ExportTitle => ["Saving to your stick", "Speichern auf deinem Stick"],
        ExportWriting => ["Writing and checking your file", "Datei wird geschrieben und geprüft"],
        ExportDontPull => ["Please leave the stick in", "Bitte den Stick stecken lassen"],
        DoneTitle => ["All done!", "Fertig!"],
        DoneFile => ["Your avatar is on your stick as {}", "Dein Avatar ist auf deinem Stick: {}"],
        DoneTakeStick => ["You can take your stick now", "Du kannst deinen Stick jetzt abziehen"],
        DoneWaitStick => ["Wait a moment before you pull the stick", "Warte kurz, bevor du den Stick abziehst"],
        DoneFinish => ["Finish", "Beenden"],
        ErrorCameraTitle => ["The camera is not working", "Die Kamera funktioniert gerade nicht"],
        ErrorCameraWay => [
            "Please ask a member of staff. The booth starts again by itself once the camera is back.",
            "Bitte sprich das Personal an. Die Box startet von selbst neu, sobald die Kamera wieder da ist.",
        ],
        ErrorNoStickTitle => ["No USB stick found", "Kein USB-Stick gefunden"],
        ErrorNoStickWay => [
            "Put your stick into the slot below the screen, then tap Try again.",
            "Steck deinen Stick in den Schlitz unter dem Bildschirm und tippe auf Nochmal versuchen.",
        ],
        ErrorStickFullTitle => ["Your stick is full", "Dein Stick ist voll"],
        ErrorStickFullWay => [
            "Use another stick (your avatar needs about 5 MB), then tap Try again.",
            "Nimm einen anderen Stick (dein Avatar braucht etwa 5 MB) und tippe auf Nochmal versuchen.",
        ],
        ErrorStickPulledTitle => ["The stick came out too early", "Der Stick wurde zu früh abgezogen"],
        ErrorStickPulledWay => [
            "Put it back in and tap Try again. Your avatar is still here.",
            "Steck ihn wieder ein und tippe auf Nochmal versuchen. Dein Avatar ist noch da.",
        ],
        ErrorReconTitle => ["Sorry, that did not work", "Das hat leider nicht geklappt"],
        ErrorReconWay => [
            "It works best standing straight, feet on the line, arms a little out. Shall we try once more?",
            "Am besten klappt es gerade stehend, Füße auf der Linie, Arme etwas abgespreizt. Nochmal?",
        ],
        TryAgain => ["Try again", "Nochmal versuchen"],
        ErrorRetake => ["Take a new photo", "Neues Foto"],
        ErrorGiveUp => ["Finish", "Beenden"],
        DeleteConfirmTitle => ["Delete your photo and avatar?", "Foto und Avatar löschen?"],
        DeleteConfirmBody => [
            "Nothing is kept. The booth goes back to the start.",
            "Nichts wird aufbewahrt. Die Box geht zurück zum Anfang.",
        ],
        DeleteConfirmYes => ["Yes, delete", "Ja, löschen"],
        DeleteConfirmNo => ["No, go back", "Nein, zurück"],
        IdleTitle => ["Are you still there?", "Bist du noch da?"],
        IdleBody => [
            "In {} seconds everything is deleted and the booth starts over.",
            "In {} Sekunden wird alles gelöscht und die Box beginnt von vorn.",
        ],
        IdleContinue => ["I'm still here", "Ich bin noch da"],
        OperatorTitle => ["Operator", "Betreiber"],
        OperatorPin => ["Enter the PIN", "PIN eingeben"],
        OperatorWrongPin => ["Wrong PIN", "Falsche PIN"],
        OperatorCounters => ["Counters", "Zähler"],
        OperatorHealth => ["Health", "Zustand"],
        OperatorWipe => ["Wipe spool", "Spool leeren"],
        OperatorClose => ["Close", "Schließen"],
        OperatorErrors => ["Last errors", "Letzte Fehler"],
        OperatorNoErrors => ["none since the daemon started", "keine seit dem Start des Dienstes"],
        OperatorStop => ["Stop the booth", "Kabine anhalten"],
        OperatorPowerOff => ["Power off", "Ausschalten"],
        OperatorConfirm => ["Tap again to confirm", "Zum Bestätigen nochmal tippen"],
        OperatorClear => ["Clear", "Löschen"],
    }
}

pub fn text(lang: Lang, t: Text) -> &'static str {
    row(t)[lang as usize]
}

/// `text` with each `{}` replaced by the next value.
pub fn fill(template: &str, values: &[&str]) -> String {
    let mut out = String::with_capacity(template.len() + 16);
    let mut parts = template.split("{}");
    out.push_str(parts.next().unwrap_or(""));
    for (k, part) in parts.enumerate() {
        out.push_str(values.get(k).copied().unwrap_or(""));
        out.push_str(part);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_text_is_translated_with_the_same_placeholders() {
        for &t in Text::ALL {
            let [en, de] = row(t);
            assert!(!en.trim().is_empty() && !de.trim().is_empty(), "{t:?}");
            assert_eq!(en.matches("{}").count(), de.matches("{}").count(), "{t:?}: placeholders differ");
            if !matches!(t, Text::OperatorTitle) {
                assert_ne!(en, de, "{t:?} is not translated");
            }
        }
        // ALL lists every variant once (its length equals the last variant's index + 1).
        assert_eq!(Text::ALL.len(), Text::OperatorClear as usize + 1);
        for (k, &t) in Text::ALL.iter().enumerate() {
            assert_eq!(t as usize, k, "{t:?} is out of order in Text::ALL");
        }
    }

    #[test]
    fn fill_replaces_placeholders_in_order() {
        assert_eq!(fill("About {} seconds left", &["12"]), "About 12 seconds left");
        assert_eq!(fill("{} and {}", &["a", "b"]), "a and b");
        assert_eq!(fill("none", &["x"]), "none");
    }
}
