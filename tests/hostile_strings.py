"""What a stranger might put in an entry's strings (issue 44): what add takes and every page must
show as text, and what add and check refuse in one line. Shared by tests/test_leaderboard.py
(add, render, check) and tests/test_site.py (the site)."""

ACCEPTED = ["<script>alert(1)</script>", "<img src=x onerror=alert(1)>", "a | b | c", "| --- | --- |",
            "[click](javascript:alert(1))", "**bold** _it_ `code` ~~s~~", "&lt;b&gt; &amp;", "#1 > all \\ |"]
REFUSED = [("method", "two\nlines"), ("method", "nul\x00"), ("method", "rtl \u202egnp.exe"),
           ("method", "x" * 1_000_000), ("config", "tab\there"), ("url", "javascript:alert(1)"),
           ("url", "data:text/html,<script>alert(1)</script>"), ("url", 'https://x.org/" onmouseover="a'),
           ("url", "https://x.org/a b"), ("url", "ftp://x.org/")]
