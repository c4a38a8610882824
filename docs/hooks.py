"""MkDocs hooks: pages that are generated from the code, so they cannot drift from it."""

from __future__ import annotations

from sbi_churn.tables import SCHEMAS

PLACEHOLDER = "<!-- generated:schemas -->"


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


def on_page_markdown(markdown: str, page, config, files) -> str:
    if PLACEHOLDER not in markdown:
        return markdown
    return markdown.replace(
        PLACEHOLDER, "\n\n".join(_schema_table(schema) for schema in SCHEMAS.values())
    )
