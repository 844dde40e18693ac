#pragma once
/// \file study_command.h
/// `fracture-sim study`: parses its arguments, runs the study (and the figures), writes the
/// files and prints a summary.

#include <string>
#include <vector>

namespace bf::study {

/// Runs `fracture-sim study` with the arguments after the command word. Returns the exit
/// status (0; 1 is thrown as bf::Error for a bad --out). A usage error leaves its message in
/// `usage` and returns 2.
int studyCommand(const std::vector<std::string>& args, std::string& usage);

}  // namespace bf::study
