<?xml version="1.0" encoding="UTF-8"?>
<!-- written by networks/make_plain_xml.py -->
<nodes>
    <node id="C" x="0.00" y="0.00" type="priority"/>
    <node id="E_in_end" x="313.60" y="0.00" type="priority"/>
    <node id="E_out_end" x="213.60" y="0.00" type="priority"/>
    <node id="N_in_end" x="0.00" y="313.60" type="priority"/>
    <node id="N_out_end" x="0.00" y="213.60" type="priority"/>
    <node id="W_in_end" x="-313.60" y="0.00" type="priority"/>
    <node id="W_out_end" x="-213.60" y="0.00" type="priority"/>
    <node id="S_in_end" x="-0.00" y="-313.60" type="priority"/>
    <node id="S_out_end" x="-0.00" y="-213.60" type="priority"/>
</nodes>
