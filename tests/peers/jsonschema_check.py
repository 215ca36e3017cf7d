"""Validates TOML files against a JSON Schema with the `jsonschema` package (Draft 2020-12):
the peer that says whether posewatch's schema means what `posewatch check` enforces.

Usage: jsonschema_check.py SCHEMA.json FILE.toml...
Prints one JSON line per file: {"file": ..., "errors": [messages]}. Exit 2 if the schema
itself is not a valid Draft 2020-12 schema."""

import json
import sys
import tomllib

import jsonschema


def main():
    schema = json.load(open(sys.argv[1]))
    try:
        jsonschema.Draft202012Validator.check_schema(schema)
    except jsonschema.SchemaError as e:
        print(f"not a Draft 2020-12 schema: {e.message}", file=sys.stderr)
        sys.exit(2)
    validator = jsonschema.Draft202012Validator(schema)
    for path in sys.argv[2:]:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
        errors = [e.message for e in validator.iter_errors(doc)]
        print(json.dumps({"file": path, "errors": errors}))


if __name__ == "__main__":
    main()
