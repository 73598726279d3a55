"""Written forms to spoken words before the dictionary lookup: numbers ("15th" -> "fifteenth",
"1455" -> "fourteen fifty five", "1,455" -> "one thousand four hundred fifty five", "3.5", "50%",
"$20", "10:30", "1990s"), abbreviations ("Mr." -> "mister") and letter acronyms ("D.C.", "FBI").
ASR (Whisper) writes these forms; a pronouncing dictionary has none of them."""

from __future__ import annotations

import re

_ONES = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten", "eleven",
         "twelve", "thirteen", "fourteen", "fifteen", "sixteen", "seventeen", "eighteen", "nineteen")
_TENS = ("", "", "twenty", "thirty", "forty", "fifty", "sixty", "seventy", "eighty", "ninety")
_SCALES = ((10 ** 12, "trillion"), (10 ** 9, "billion"), (10 ** 6, "million"), (1000, "thousand"))
# the last word of a cardinal -> its ordinal (the rest take "th", "y" -> "ieth")
_ORDINAL = {"one": "first", "two": "second", "three": "third", "five": "fifth", "eight": "eighth",
            "nine": "ninth", "twelve": "twelfth"}
# Common English abbreviations as ASR and transcripts write them (lower case, without the dot).
ABBREVIATIONS = {
    "mr": "mister", "mrs": "missus", "ms": "miz", "dr": "doctor", "prof": "professor", "st": "saint",
    "jr": "junior", "sr": "senior", "vs": "versus", "etc": "et cetera", "gov": "governor",
    "sen": "senator", "rep": "representative", "gen": "general", "capt": "captain", "lt": "lieutenant",
    "sgt": "sergeant", "mt": "mount",
}
_NEEDS_DOT = {"st", "gov", "sen", "rep", "gen", "mt", "prof"}  # words too without the dot
_CAPITAL_LETTERS = {"us", "uk", "eu", "un"}  # words in lower case, letters in capitals ("the US")
_SYMBOLS = {"&": " and ", "%": " percent ", "+": " plus ", "=": " equals ", "@": " at "}


def cardinal(n: int) -> list[str]:
    """0 <= n < 10**15 as words: 1455 -> one thousand four hundred fifty five."""
    if n < 20:
        return [_ONES[n]]
    if n < 100:
        return [_TENS[n // 10]] + ([_ONES[n % 10]] if n % 10 else [])
    if n < 1000:
        return [_ONES[n // 100], "hundred"] + (cardinal(n % 100) if n % 100 else [])
    for scale, name in _SCALES:
        if n >= scale:
            return cardinal(n // scale) + [name] + (cardinal(n % scale) if n % scale else [])
    raise ValueError(n)  # pragma: no cover - every n >= 1000 has a scale


def ordinal(n: int) -> list[str]:
    """21 -> twenty first, 15 -> fifteenth, 100 -> one hundredth."""
    words = cardinal(n)
    last = words[-1]
    if last in _ORDINAL:
        last = _ORDINAL[last]
    elif last.endswith("y"):
        last = last[:-1] + "ieth"
    else:
        last += "th"
    return words[:-1] + [last]


def year(n: int) -> list[str]:
    """A four-digit year as said: 1455 -> fourteen fifty five, 1905 -> nineteen oh five,
    1900 -> nineteen hundred, 2000 -> two thousand, 2008 -> two thousand eight, 2019 -> twenty nineteen."""
    hi, lo = divmod(n, 100)
    if n % 1000 == 0 or 2000 <= n <= 2009:
        return cardinal(n)
    if lo == 0:
        return cardinal(hi) + ["hundred"]
    return cardinal(hi) + (["oh", _ONES[lo]] if lo < 10 else cardinal(lo))


def _plural(words: list[str]) -> list[str]:
    last = words[-1]
    return words[:-1] + [last[:-1] + "ies" if last.endswith("y") else last + "s"]


def _number(token: str) -> list[str]:
    """Words for one numeric token (digits with optional , . suffix); [] when it is not one."""
    m = re.fullmatch(r"(\d{1,3}(?:,\d{3})+|\d+)(?:\.(\d+))?(st|nd|rd|th|s|'s)?", token)
    if m is None:
        return []
    whole, frac, suffix = m.group(1), m.group(2), m.group(3)
    n = int(whole.replace(",", ""))
    if len(whole) > 15:
        return [_ONES[int(d)] for d in whole if d.isdigit()]
    if suffix in ("st", "nd", "rd", "th") and frac is None:
        return ordinal(n)
    is_year = frac is None and "," not in whole and len(whole) == 4 and 1100 <= n <= 2099
    words = year(n) if is_year else cardinal(n)
    if len(whole) > 1 and whole.startswith("0") and "," not in whole:
        words = [_ONES[int(d)] for d in whole]  # "007", a code: digit by digit
    if frac is not None:
        words = words + ["point"] + [_ONES[int(d)] for d in frac]
    if suffix in ("s", "'s"):
        words = _plural(words)  # 1990s -> nineteen nineties
    return words


def _money(m: re.Match) -> str:
    amount = m.group(1).replace(",", "")
    dollars, _, cents = amount.partition(".")
    words = cardinal(int(dollars)) + ["dollar" if int(dollars) == 1 else "dollars"]
    if cents and int(cents):
        words += cardinal(int(cents[:2].ljust(2, "0"))) + ["cents"]
    return " " + " ".join(words) + " "


def _clock(m: re.Match) -> str:
    h, mm = int(m.group(1)), int(m.group(2))
    rest = [] if mm == 0 else (["oh", _ONES[mm]] if mm < 10 else cardinal(mm))
    return " " + " ".join(cardinal(h) + (rest or ["o'clock"])) + " "


def _acronym(m: re.Match) -> str:
    """D.C. / U.S.A. -> letters."""
    return " " + " ".join(m.group(0).replace(".", "").lower()) + " "


def spoken_words(text: str, known=None) -> list[str]:
    """Lower-case spoken words of a text: letters and inner apostrophes, with numbers, symbols,
    abbreviations and acronyms spelled out. known(word) -> bool, when given, keeps an upper-case
    word as one word when the dictionary has it ("NASA"), else it is read letter by letter ("FBI")."""
    text = text.replace("\u2019", "'")
    text = re.sub(r"\$(\d[\d,]*(?:\.\d+)?)", _money, text)
    text = re.sub(r"\b(\d{1,2}):(\d{2})\b", _clock, text)
    text = re.sub(r"\b(?:[A-Za-z]\.){2,}", _acronym, text)
    for sym, word in _SYMBOLS.items():
        text = text.replace(sym, word)
    shouting = not re.search(r"[a-z]", text)  # an all-capitals text has no acronyms to tell apart
    out: list[str] = []
    for token in re.findall(r"[A-Za-z]+(?:'[A-Za-z]+)*\.?|\d[\d,.]*(?:st|nd|rd|th|'s|s)?", text):
        if token[0].isdigit():
            token = token.rstrip(",.")
            words = _number(token)
            out += words or [_ONES[int(d)] for d in token if d.isdigit()]
            continue
        dot = token.endswith(".")
        word = token.rstrip(".")
        low = word.lower()
        if low in ABBREVIATIONS and (dot or low not in _NEEDS_DOT):
            out += ABBREVIATIONS[low].split()
        elif (not shouting and 2 <= len(word) <= 5 and word.isupper() and word.isalpha()
              and (low in _CAPITAL_LETTERS or not (known is not None and known(low)))):
            out += list(low)
        else:
            out.append(low)
    return out
