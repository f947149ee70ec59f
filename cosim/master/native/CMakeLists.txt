# The master's stepping loop in C, which cosim/master/native.py loads with ctypes.
# Included from fmu/CMakeLists.txt, so `pip install .` builds it into cosim/master/.
add_library(cosim_native SHARED loop.c)
target_include_directories(cosim_native PRIVATE "${FMI2_INCLUDE_DIR}" "${GLUE}")
# numpy multiplies, then adds: a contracted multiply-add would round differently
# and break the bit-for-bit agreement with the Python loop.
target_compile_options(cosim_native PRIVATE -O2 -Wall -Wextra -ffp-contract=off)
if(NOT WIN32)
  target_link_libraries(cosim_native PRIVATE m)
endif()
set_target_properties(cosim_native PROPERTIES PREFIX "" C_VISIBILITY_PRESET hidden)
if(SKBUILD)
  install(TARGETS cosim_native LIBRARY DESTINATION cosim/master RUNTIME DESTINATION cosim/master)
endif()
