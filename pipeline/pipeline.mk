PIPELINE_SRCS += $(wildcard pipeline/*.c)
# The centre search's 16-bit loops (pc_center.c) are written for the vectoriser, which -O2 keeps
# to its cheapest cases: -O3 for that file (make bench-instr shows the instructions it saves).
$(BUILD)/pipeline/pc_center.o: PIPE_CFLAGS += -O3
