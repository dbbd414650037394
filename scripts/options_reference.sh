#!/usr/bin/env bash
# Writes docs/options.md, the options reference, from the option structs themselves: each command's
# `d3vo CMD --print-options` (every key, its default, what its checks say it must be). Run it after
# changing an option; a test fails while docs/options.md differs from what the binary prints.
set -euo pipefail
cd "$(dirname "$0")/.."
d3vo=build/tools/d3vo
[ -x "$d3vo" ] || scripts/setup.sh >/dev/null
# Each command with a placeholder for its positional argument (options are resolved before it is read).
commands=("synth" "train DATA" "export RUN" "infer INPUT" "eval-depth INPUT" "vo DATASET" "eval-odom"
          "report RUN" "info DATASET" "demo" "bench")
{
  echo "# Options reference"
  echo
  echo "Every option of every command, generated from the option structs by \`scripts/options_reference.sh\`"
  echo "(\`d3vo CMD --print-options\`): the key path for \`--set\` and \`--config\` files, its default, and what"
  echo "the command's checks say it must be (its kind where no check limits it; a limit that depends on another"
  echo "option is shown for the defaults). \`d3vo CMD ... --print-config\` prints the options a run would use,"
  echo "after \`--config\`, \`--mode\` and \`--set\`, as a \`--config\` file."
  echo "What the options do: [commands.md](commands.md)."
  for spec in "${commands[@]}"; do
    read -r name positional <<<"$spec"
    echo
    echo "## \`d3vo $spec\`"
    echo
    "$d3vo" "$name" ${positional:+x} --print-options
  done
} > docs/options.md
echo "wrote docs/options.md"
