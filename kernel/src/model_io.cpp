// The one translation unit that includes Pinocchio's serialization (slow to compile; rarely changes).
#include <string>

#include "pinocchio/multibody.hpp"
#include "pinocchio/serialization.hpp"

#include "softtip/model_io.hpp"

namespace softtip {

pinocchio::Model model_from_string(const std::string &text) {
  pinocchio::Model model;
  model.loadFromString(text);
  return model;
}

}  // namespace softtip
