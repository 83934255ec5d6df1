#version 450
// Deliberately broken: the build-system test checks that glslang's error names file and line.
layout(local_size_x = 64) in;
void main() {
  undeclared_variable = 1;
}
