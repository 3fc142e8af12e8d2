// The robot model crosses from Python as model.saveToString(): exact, any URDF Python validated.
#pragma once
#include <string>

#include "pinocchio/multibody.hpp"

namespace softtip {
pinocchio::Model model_from_string(const std::string &text);
}
