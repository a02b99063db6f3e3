<?xml version="1.0" encoding="UTF-8"?>
<!-- written by networks/make_plain_xml.py -->
<nodes>
    <node id="Ex" x="20.67" y="-7.52" type="priority"/>
    <node id="Ee" x="20.67" y="7.52" type="priority"/>
    <node id="Nx" x="7.52" y="20.67" type="priority"/>
    <node id="Ne" x="-7.52" y="20.67" type="priority"/>
    <node id="Wx" x="-20.67" y="7.52" type="priority"/>
    <node id="We" x="-20.67" y="-7.52" type="priority"/>
    <node id="Sx" x="-7.52" y="-20.67" type="priority"/>
    <node id="Se" x="7.52" y="-20.67" type="priority"/>
    <node id="E_in_end" x="325.52" y="7.52" type="priority"/>
    <node id="E_out_end" x="225.52" y="-7.52" type="priority"/>
    <node id="N_in_end" x="-7.52" y="325.52" type="priority"/>
    <node id="N_out_end" x="7.52" y="225.52" type="priority"/>
    <node id="W_in_end" x="-325.52" y="-7.52" type="priority"/>
    <node id="W_out_end" x="-225.52" y="7.52" type="priority"/>
    <node id="S_in_end" x="7.52" y="-325.52" type="priority"/>
    <node id="S_out_end" x="-7.52" y="-225.52" type="priority"/>
</nodes>
