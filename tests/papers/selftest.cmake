# package_papers_selftest: runs cmake/CheckPapers.cmake on a fixture whose header has one wrong
# citation per line and checks that each is reported (and that the listed ones are not).
execute_process(COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${FIXTURE} -P ${CHECK}
                RESULT_VARIABLE _rc OUTPUT_VARIABLE _out ERROR_VARIABLE _err)
set(_all "${_out}${_err}")
set(_fail "")
if(_rc EQUAL 0)
  string(APPEND _fail "the check passed on a fixture with wrong citations\n")
endif()
foreach(_want
    "cites.hpp:6: cites Krupa 2003 eq. \\(5\\)"
    "cites.hpp:7: cites Krupa 2003 eq. \\(18\\)"
    "cites.hpp:8: cites Krupa 2003 eq. \\(7\\)"
    "cites.hpp:9: cites Krupa 2003 Fig. 9"
    "cites.hpp:9: cites Krupa 2003 Table II"
    "cites.hpp:10: cites Tamadazte 2014 eq. \\(1\\)"
    "cites.hpp:11: 'eq. 4': write equations"
    "cites.hpp:11: 'Sec. III': write sections"
    "cites.hpp:11: '§III-A': write sections"
    "cites.hpp:12: 'Krupa et al. 2003': write 'Krupa 2003'"
    "cites.hpp:12: 'Krupa 2002': unknown paper"
    "cites.hpp:13: 'eq. \\(3\\)' without a paper"
    "cites.hpp:14: cites Krupa 2003 eq. \\(99\\)"
    "cites.hpp:15: cites Krupa 2003 eq. \\(18\\)"
    "cites.hpp:15: cites Krupa 2003 eq. \\(19\\)"
    "cites.hpp:15: cites Krupa 2003 eq. \\(8\\)"
    "cites.hpp:16: cites Krupa 2003 Table III"
    "cites.hpp:16: 'equation 3': write equations"
    "cites.hpp:16: 'Figure 8': write figures"
    "'tests/missing_test.cpp' does not exist"
    "'trocar/fake/gone.hpp' does not exist")
  if(NOT _all MATCHES "${_want}")
    string(APPEND _fail "not reported: ${_want}\n")
  endif()
endforeach()
foreach(_line 4 5 17)
  if(_all MATCHES "cites.hpp:${_line}:")
    string(APPEND _fail "a listed citation on line ${_line} was reported\n")
  endif()
endforeach()
if(_all MATCHES "cites Krupa 2003 eq. \\(1[2-7]\\)" OR _all MATCHES "cites Krupa 2003 Table I,")
  string(APPEND _fail "a listed equation of a range was reported\n")
endif()
if(_fail)
  message(FATAL_ERROR "CheckPapers self-test:\n${_fail}--- check output ---\n${_all}")
endif()
message(STATUS "CheckPapers self-test ok")
