"""Vocabulary, TextGrid round trip, the frame-centre rule, and pocketsphinx alignment on real speech."""


import numpy as np
import pytest

from pdgs.errors import FormatError
from pdgs.phonemes import (
    BILABIALS,
    PHONES,
    VOCAB_SIZE,
    Tier,
    clean_intervals,
    id_to_phone,
    phone_to_id,
    phonemes_for_audio,
    read_textgrid,
    tokens_for_frames,
    write_textgrid,
)
from pdgs.phonemes.g2p import normalize_words, pronounce, rule_g2p

from media import SHARED, SPEECH, needs_shared


def test_vocabulary():
    assert VOCAB_SIZE == 41 and PHONES[0] == "SIL" and PHONES[-1] == "SP"
    assert len(set(PHONES)) == 41
    assert phone_to_id("AH0") == phone_to_id("ah") == PHONES.index("AH")
    assert phone_to_id("sil") == phone_to_id("") == phone_to_id("spn") == 0
    assert phone_to_id("sp") == 40
    assert id_to_phone(phone_to_id("ZH")) == "ZH"
    with pytest.raises(ValueError):
        phone_to_id("QQ")


def test_textgrid_round_trip(tmp_path):
    tiers = [Tier("words", ((0.1, 0.5, 'say "hi"'),)), Tier("phones", ((0.1, 0.3, "HH"), (0.3, 0.5, "AY1")))]
    p = tmp_path / "a.TextGrid"
    write_textgrid(p, tiers, 0.0, 1.0)
    back = read_textgrid(p)
    assert [t.name for t in back] == ["words", "phones"]
    assert back[0].intervals == ((0.0, 0.1, ""), (0.1, 0.5, 'say "hi"'), (0.5, 1.0, ""))
    assert back[1].intervals[1:3] == ((0.1, 0.3, "HH"), (0.3, 0.5, "AY1"))
    short = 'File type = "ooTextFile"\nObject class = "TextGrid"\n0\n1\n<exists>\n1\n' \
            '"IntervalTier"\n"phones"\n0\n1\n2\n0\n0.5\n"M"\n0.5\n1\n""\n'
    (tmp_path / "s.TextGrid").write_text(short)
    assert read_textgrid(tmp_path / "s.TextGrid")[0].intervals == ((0.0, 0.5, "M"), (0.5, 1.0, ""))
    (tmp_path / "bad.TextGrid").write_text("hello")
    with pytest.raises(FormatError):
        read_textgrid(tmp_path / "bad.TextGrid")


def test_clean_and_frame_centre_rule():
    ivs = clean_intervals([(0.05, 0.1, "m"), (0.2, 0.3, "AA1"), (0.9, 1.0, "sil")], 1.0)
    assert ivs[0] == (0.0, 0.05, "SIL") and ivs[-1][1] == 1.0
    assert [lab for _, _, lab in ivs] == ["SIL", "M", "SP", "AA", "SIL"]
    tok = tokens_for_frames(ivs, 25)
    # frame 1 centre 0.06 s is in M; frame 5 centre 0.22 in AA; frame 2 centre 0.1 starts SP (half-open)
    assert id_to_phone(tok[1]) == "M" and id_to_phone(tok[2]) == "SP" and id_to_phone(tok[5]) == "AA"
    assert tok.dtype == np.int16 and tok.shape == (25,)


def test_g2p():
    assert normalize_words("Hello, World's 2 cats!") == ["hello", "world's", "two", "cats"]
    assert pronounce("hello")[1] == "cmudict"
    phones, src = pronounce("zxqblorp")
    assert src == "rules" and all(p in PHONES for p in phones)
    assert rule_g2p("shmoo") == ["SH", "M", "UW"]


def _words_in_order(info, words):
    return [w for _, _, w in info["words"]] == words


# the committed synthetic sentences, and real read speech where ../shared/data is present
@pytest.mark.parametrize("path", [SPEECH / "peter.flac", SPEECH / "mother.flac",
                                  *(pytest.param(SHARED / "speech" / f"{n}.flac", marks=needs_shared, id=n)
                                    for n in ("lj001_0001", "lj001_0003", "jfk_11s"))],
                         ids=lambda p: p.stem)
def test_transcripts_align_word_by_word(path):
    from pdgs.features import load_audio
    audio = load_audio(path)
    text = path.with_suffix(".txt").read_text()
    ivs, info = phonemes_for_audio(audio, transcript=text)
    assert info["source"] == "forced_alignment", info["warnings"]
    assert _words_in_order(info, normalize_words(text))
    starts = [s for s, _, _ in info["words"]]
    assert starts == sorted(starts)
    assert ivs[0][0] == 0.0 and abs(ivs[-1][1] - audio.size / 16000) < 1e-9
    assert any(lab in BILABIALS for _, _, lab in ivs)


def test_wrong_transcript_is_reported_and_falls_back():
    from pdgs.features import load_audio
    audio = load_audio(SPEECH / "mother.flac")
    ivs, info = phonemes_for_audio(audio, transcript=(SPEECH / "peter.txt").read_text())
    assert info["source"] != "forced_alignment"
    assert any("alignment failure" in w for w in info["warnings"])
    assert any(lab in BILABIALS for _, _, lab in ivs)


def test_textgrid_input_is_used(tmp_path):
    p = tmp_path / "mfa.TextGrid"
    tiers = [Tier("words", ((0.0, 0.5, "ma"),)), Tier("phones", ((0.0, 0.2, "m"), (0.2, 0.5, "aa1")))]
    write_textgrid(p, tiers, 0.0, 0.5)
    ivs, info = phonemes_for_audio(np.zeros(8000, np.float32), textgrid=p)
    assert info["source"] == "textgrid" and [lab for _, _, lab in ivs] == ["M", "AA"]
