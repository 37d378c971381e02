"""Reading instructions and cues: counts ("press the button three times", a card saying "2"),
clauses ("from X to Y"), object lists ("the butter, then the popcorn") and the scene's names
mentioned in a sentence. Searches are ASCII case-insensitive and return slices of the original
text, trimmed (as the Rust SDK's, so a program ported from Rust reads instructions the same way).
"""

_LOWER = str.maketrans("ABCDEFGHIJKLMNOPQRSTUVWXYZ", "abcdefghijklmnopqrstuvwxyz")

_WORDS = {
    "once": 1,
    "twice": 2,
    "thrice": 3,
    "one": 1,
    "two": 2,
    "three": 3,
    "four": 4,
    "five": 5,
    "six": 6,
    "seven": 7,
    "eight": 8,
    "nine": 9,
    "ten": 10,
    "single": 1,
}

_U32_MAX = (1 << 32) - 1


def ascii_lower(text):
    return text.translate(_LOWER)


def _tokens(text):
    token = []
    for c in text:
        if c.isalnum():
            token.append(c)
        elif token:
            yield "".join(token)
            token = []
    if token:
        yield "".join(token)


def parse_count(text):
    """The first count in `text`: digits ("3", "x4") or a word ("twice", "three"); None when
    there is none, or when the first number is over 1000."""
    if text is None:
        return None
    for token in _tokens(text.lower()):
        digits = token.lstrip("x").rstrip("x")
        if digits and all("0" <= c <= "9" for c in digits):
            n = int(digits)
            return n if n <= 1000 and n <= _U32_MAX else None
        n = _WORDS.get(token)
        if n is not None:
            return n
    return None


def between(text, start, end):
    """The text between the first `start` and the next `end` after it (to the end when `end` is
    empty), trimmed; None when either is missing."""
    lower = ascii_lower(text)
    at = lower.find(ascii_lower(start))
    if at < 0:
        return None
    begin = at + len(start)
    if end:
        stop = lower.find(ascii_lower(end), begin)
        if stop < 0:
            return None
    else:
        stop = len(text)
    return text[begin:stop].strip()


def after(text, start):
    """The text after the first `start`, trimmed."""
    return between(text, start, "")


def strip_article(phrase):
    """`phrase` without a leading "the ", "a " or "an "."""
    trimmed = phrase.strip()
    lower = ascii_lower(trimmed)
    for article in ("the ", "a ", "an "):
        if lower.startswith(article):
            return trimmed[len(article) :].lstrip()
    return trimmed


def split_list(text):
    """The items of a list: "the butter, then the popcorn and the cookies" -> [butter, popcorn,
    cookies]."""
    marked = "," + ascii_lower(text) + ","
    for separator in (", and then ", ", then ", ", and ", " and then ", " and ", " then "):
        marked = marked.replace(separator, ",")
    return [item for item in (strip_article(i) for i in marked.split(",")) if item]


def _is_word_char(c):
    return c.isascii() and c.isalnum()


def mentions(text, names):
    """The `names` that `text` mentions as whole words, in the order they appear (a longer name
    that contains a shorter one wins: "plate 2", not "plate")."""
    lower = ascii_lower(text)
    found = []
    seen = set()
    for name in names:
        needle = ascii_lower(name)
        if not needle:
            continue
        at = lower.find(needle)
        while at >= 0:
            end = at + len(needle)
            if (at == 0 or not _is_word_char(lower[at - 1])) and (
                end >= len(lower) or not _is_word_char(lower[end])
            ):
                break
            at = lower.find(needle, end)
        if at >= 0 and name not in seen:
            seen.add(name)
            found.append((at, len(needle), name))
    spans = [(at, at + n) for at, n, _ in found]
    kept = [
        (at, n, name)
        for at, n, name in found
        if not any(s <= at and at + n <= e and e - s > n for s, e in spans)
    ]
    kept.sort(key=lambda f: (f[0], -f[1]))
    return [name for _, _, name in kept]
