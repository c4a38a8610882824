"""MkDocs hooks: pages that are generated from the code, so they cannot drift from it."""

from __future__ import annotations

import re
from pathlib import Path

from sbi_churn.tables.schema import SCHEMAS

PLACEHOLDER = "<!-- generated:schemas -->"
BENCHMARK_STATUS = "<!-- generated:benchmark-status -->"
BENCHMARK_REGENERATE = "<!-- generated:benchmark-regenerate -->"
BENCHMARK_DIR = Path(__file__).resolve().parents[1] / "sbi_churn" / "data" / "benchmark"
ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: ``::: module`` directives of mkdocstrings, with their indented options block.
AUTODOC = re.compile(r"^::: (?P<module>[\w.]+)\n(?P<options>(?:[ \t]+.*\n)*)", re.M)
#: The data card's page in the site, and the files of the benchmark folder it shows.
CARD_PAGE = "benchmark/data-card.md"
CARD_FIGURES = ("figure1_pass_vs_churn.png",)


def _schema_table(schema) -> str:
    lines = [
        f"## {schema.kind.capitalize()}",
        "",
        schema.doc + f" Key: `({', '.join(schema.key)})`.",
        "",
        "| column | type | required | meaning |",
        "|---|---|---|---|",
    ]
    for column in schema.columns:
        lines.append(
            f"| `{column.name}` | {column.describe()} | {'yes' if column.required else 'no'} "
            f"| {column.doc} |"
        )
    if schema.rules:
        lines += [
            "",
            "Rules on every row: " + ", ".join(f"`{a} <= {b}`" for a, b in schema.rules) + ".",
        ]
    if schema.open_columns:
        extra = f"{schema.extra_kind} " if schema.extra_kind else ""
        lines += ["", f"Further {extra}columns are allowed."]
    return "\n".join(lines)


def benchmark_status(folder: Path = BENCHMARK_DIR) -> str:
    """What the bundled benchmark folder holds right now, in a sentence or an admonition."""
    card = folder / "README.md"
    if card.is_file():
        files = sorted(p.name for p in folder.iterdir() if p.is_file() and p.name != "README.md")
        listing = ", ".join(f"`{name}`" for name in files)
        return (
            f"The dataset is bundled in `sbi_churn/data/benchmark/` ({listing}). Its "
            "[data card](data-card.md) (`sbi_churn/data/benchmark/README.md`) says how it was "
            "made, with every setting and figure computed from the files."
        )
    return (
        '!!! note "Being generated"\n'
        "    The benchmark dataset is being generated and is not bundled in this version yet\n"
        "    (`sbi_churn/data/benchmark/` holds no data card). The commands below regenerate it;\n"
        "    its data card will be `sbi_churn/data/benchmark/README.md`."
    )


def benchmark_regenerate() -> str:
    """The data card's regeneration commands as a code block."""
    from sbi_churn.virtual_humans.card import REGENERATE

    return "```bash\n" + REGENERATE.rstrip("\n") + "\n```"


def readme_block(marker: str, readme: Path = README) -> str:
    """The fenced code block that follows ``<!-- readme:MARKER -->`` in the README."""
    text = readme.read_text()
    start = text.index(f"<!-- readme:{marker} -->")
    fence = text.index("```", start)
    end = text.index("```", text.index("\n", fence)) + 3
    return text[fence:end]


def module_source(module: str, root: Path = ROOT) -> Path | None:
    """The source file of a documented module in this checkout, or None if it is not there.

    ``env`` and ``agents`` are the top-level folders that install as ``sbi_churn.env`` and
    ``sbi_churn.agents``.
    """
    parts = module.split(".")
    base = root.joinpath(*parts)
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def drop_absent_modules(markdown: str) -> str:
    """Replace autodoc directives of modules missing from this checkout with a note.

    Parts of the package land at different times; a page should say which module is not in
    this checkout rather than fail the strict build.
    """

    def replace(match: re.Match) -> str:
        module = match.group("module")
        if module_source(module) is not None:
            return match.group(0)
        return f'!!! note "`{module}`"\n    This module is not in this version yet.\n'

    return AUTODOC.sub(replace, markdown)


def data_card_page(folder: Path = BENCHMARK_DIR) -> str:
    """The data card as a site page (the card itself, or a note while it does not exist)."""
    card = folder / "README.md"
    if card.is_file():
        return card.read_text()
    return "# The virtual-human benchmark — data card\n\n" + benchmark_status(folder) + "\n"


def on_files(files, config):
    """Add the data card page and its figures, generated from the bundled benchmark folder."""
    from mkdocs.structure.files import File

    files.append(File.generated(config, CARD_PAGE, content=data_card_page()))
    for name in CARD_FIGURES:
        figure = BENCHMARK_DIR / name
        if figure.is_file():
            files.append(File.generated(config, f"benchmark/{name}", abs_src_path=str(figure)))
    return files


def on_page_markdown(markdown: str, page, config, files) -> str:
    if PLACEHOLDER in markdown:
        markdown = markdown.replace(
            PLACEHOLDER, "\n\n".join(_schema_table(schema) for schema in SCHEMAS.values())
        )
    if BENCHMARK_STATUS in markdown:
        markdown = markdown.replace(BENCHMARK_STATUS, benchmark_status())
    if BENCHMARK_REGENERATE in markdown:
        markdown = markdown.replace(BENCHMARK_REGENERATE, benchmark_regenerate())
    if "\n::: " in markdown or markdown.startswith("::: "):
        markdown = drop_absent_modules(markdown)
    for marker in ("main-command", "test-command"):
        placeholder = f"<!-- generated:readme-{marker} -->"
        if placeholder in markdown:
            markdown = markdown.replace(placeholder, readme_block(marker))
    return markdown
