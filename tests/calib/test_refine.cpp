int calib_refine_placeholder = 0;
