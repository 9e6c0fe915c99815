# Writes OUT (a header: LAGRAIN_VERSION, LAGRAIN_COMMIT) at every build, touching it only when the
# text changes, so a new commit is named without a reconfigure and an unchanged one rebuilds nothing.
# Called as: cmake -DSOURCE=... -DOUT=... -DVERSION=... -P version.cmake
set(commit "")
find_program(GIT git)
if(GIT)
  execute_process(COMMAND ${GIT} -C ${SOURCE} rev-parse --short=12 HEAD OUTPUT_VARIABLE commit
                  OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET RESULT_VARIABLE failed)
  if(failed)
    set(commit "")  # not a checkout (an unpacked archive): the version alone
  else()
    execute_process(COMMAND ${GIT} -C ${SOURCE} status --porcelain --untracked-files=no OUTPUT_VARIABLE changes
                    ERROR_QUIET)
    if(changes)
      string(APPEND commit ", modified")
    endif()
  endif()
endif()
set(text "#define LAGRAIN_VERSION \"${VERSION}\"\n#define LAGRAIN_COMMIT \"${commit}\"\n")
if(EXISTS ${OUT})
  file(READ ${OUT} old)
endif()
if(NOT old STREQUAL text)
  file(WRITE ${OUT} "${text}")
endif()
