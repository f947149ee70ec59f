# The chunk scanner of the MCAP reader, which traces/_scan.py loads with ctypes.
# Included from fmu/CMakeLists.txt, so `pip install .` builds it into traces/.
add_library(traces_native SHARED scan.c)
target_compile_options(traces_native PRIVATE -O2 -Wall -Wextra)
set_target_properties(traces_native PROPERTIES PREFIX "" C_VISIBILITY_PRESET hidden)
if(SKBUILD)
  install(TARGETS traces_native LIBRARY DESTINATION traces RUNTIME DESTINATION traces)
endif()
