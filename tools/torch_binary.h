// `d3vo` is built without libtorch, so that the commands that do not need it (synth, vo with the
// stand-in depth, eval-odom, info) start in about 0.2 s instead of 0.8 s of CPU. What needs
// libtorch (train, export, infer, eval-depth, demo, vo with a model, --device other than cpu) runs in
// d3vo-torch, built beside it: `d3vo` replaces itself with it (exec) on the same command line, so
// messages, outputs and exit codes are those of one d3vo.
#pragma once

namespace d3vo {

// Keeps the command line for RunInTorchBinary (main calls it first).
void RememberCommandLine(int argc, char** argv);

// Whether the command line asks for what only d3vo-torch has (a command that needs libtorch,
// --model, a --device other than cpu). A model that only the resolved options name (--config,
// --set) is found by the vo command itself (vo_command.cc), which then calls RunInTorchBinary.
bool NeedsTorch(int argc, char** argv);

// Replaces this process with d3vo-torch (the file beside this executable), same arguments. Throws
// NotImplementedError when it is not there (exit code 4, "not built") and IoError when it cannot
// be started.
[[noreturn]] void RunInTorchBinary();

}  // namespace d3vo
