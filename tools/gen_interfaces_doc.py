"""Regenerate interfaces_doc/README.md from the YAML specs (run after editing a spec)."""

import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / 'src' / 'softhand_sim'))

from softhand_sim.ros.interface_spec import load_spec, render_markdown  # noqa: E402


def main() -> int:
    page = render_markdown(load_spec(ROOT / 'interfaces_doc'))
    target = ROOT / 'interfaces_doc' / 'README.md'
    if '--check' in sys.argv:
        if not target.exists() or target.read_text() != page:
            print('interfaces_doc/README.md is out of date: run python tools/gen_interfaces_doc.py')
            return 1
        return 0
    target.write_text(page)
    print(f'wrote {target.relative_to(ROOT)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
