<?xml version="1.0" encoding="UTF-8"?>
<!-- written by networks/make_plain_xml.py -->
<edges>
    <edge id="Ein" from="E_in_end" to="C" numLanes="3" speed="20.0" priority="1"/>
    <edge id="Eout" from="C" to="E_out_end" numLanes="3" speed="20.0" priority="1"/>
    <edge id="Nin" from="N_in_end" to="C" numLanes="3" speed="20.0" priority="2"/>
    <edge id="Nout" from="C" to="N_out_end" numLanes="3" speed="20.0" priority="2"/>
    <edge id="Win" from="W_in_end" to="C" numLanes="3" speed="20.0" priority="1"/>
    <edge id="Wout" from="C" to="W_out_end" numLanes="3" speed="20.0" priority="1"/>
    <edge id="Sin" from="S_in_end" to="C" numLanes="3" speed="20.0" priority="2"/>
    <edge id="Sout" from="C" to="S_out_end" numLanes="3" speed="20.0" priority="2"/>
</edges>
