"""Command line: filled in below."""

def main(argv=None) -> int:
    raise SystemExit("not yet")
